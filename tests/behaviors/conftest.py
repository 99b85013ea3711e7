import py_trees
import pytest


@pytest.fixture(autouse=True)
def clean_blackboard():
    """Every test starts and ends with an empty blackboard."""
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()
