"""Ray code, behind the ``ray`` extra (``pip install -e ".[train,ray]"``).

Design notes and rationale: docs/agents_design.md, section ``agents/distributed/__init__.py``.
"""
