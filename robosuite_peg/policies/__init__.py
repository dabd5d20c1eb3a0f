"""Baseline policies: the privileged scripted inserter and a random policy."""

from robosuite_peg.policies.scripted import RandomPolicy, ScriptedInserter

__all__ = ["RandomPolicy", "ScriptedInserter"]
