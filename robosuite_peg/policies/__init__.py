"""Baseline policies (the privileged scripted inserter, a random policy) and the touch search any policy can wear."""

from robosuite_peg.policies.scripted import RandomPolicy, ScriptedInserter
from robosuite_peg.policies.search import SearchConfig, TouchSearch

__all__ = ["RandomPolicy", "ScriptedInserter", "SearchConfig", "TouchSearch"]
