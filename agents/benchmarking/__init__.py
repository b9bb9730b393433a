"""The tracking benchmark over the controllers and the trained policies, and its statistics.

Design notes and rationale: docs/agents_design.md, section ``agents/benchmarking/__init__.py``.
"""
