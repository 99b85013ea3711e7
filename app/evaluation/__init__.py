"""The evaluation harness: the method's protocol, its variants and the report; the expert trials.

Commands: ``rtff evaluate`` (:mod:`app.commands.evaluate`) and ``rtff expert-trials``
(:mod:`app.commands.expert_trials`).
"""
