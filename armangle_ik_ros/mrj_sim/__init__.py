"""Simulated MRJ-style 7-joint controller: a peer on a python-can bus (the default back end)."""
from .simulator import MrjSimulator

__all__ = ["MrjSimulator"]
