"""Controllers, evaluation, PPO and Ray sweeps for VibroBot-v1 (see agents/README.md).

Design notes and rationale: docs/agents_design.md, section ``agents/__init__.py``.
"""
