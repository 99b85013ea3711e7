"""The evaluation harness: the method's protocol, its variants and the report.

Entry point: ``rtff evaluate`` (:mod:`app.evaluation.command`).
"""
