"""The envelope-sizing table of docs/physical_envelope.md is what scripts/size_envelope.py
prints today, and its claim holds: every start from rest into every steady motion, nominal
and at every randomisation corner, stays inside the default envelope."""

from __future__ import annotations

import importlib.util
import re

from conftest import ROOT

from vibrobot_env.config import make_config


def _script():
    spec = importlib.util.spec_from_file_location("size_envelope", ROOT / "scripts" / "size_envelope.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sizing_table_is_current_and_every_start_fits():
    script = _script()
    rows = script.extremes(17, 1500.0, 1000.0, 0.02)
    envelope = min(make_config()["envelope"].values())
    assert max(r["transient"] for r in rows) < envelope
    doc = (ROOT / "docs" / "physical_envelope.md").read_text()
    block = re.search(r"<!-- size_envelope:begin -->\n(.*?)\n<!-- size_envelope:end -->", doc, re.S)
    assert block is not None
    assert block.group(1).strip() == script.table(rows, envelope).strip()
