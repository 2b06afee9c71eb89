"""A robot side that sends wire contract version 1: the run works, and the launcher warns once."""

from __future__ import annotations

import json

import pytest

from tests.system import test_bridge

pytestmark = pytest.mark.network


def test_a_version_1_bridge_is_accepted_and_warned_about(tmp_path, monkeypatch):
    template = test_bridge.BRIDGE.read_text()
    assert template.count("SCHEMA_VERSION = 2\n") == 1
    v1 = tmp_path / "bridge_v1.py"
    v1.write_text(template.replace("SCHEMA_VERSION = 2\n", "SCHEMA_VERSION = 1\n"))
    monkeypatch.setattr(test_bridge, "BRIDGE", v1)
    out, rc, bridge_rc, bridge_out = test_bridge._run_with_template(tmp_path / "run", "6", duration_s=2.0)
    assert rc == 0, out
    assert bridge_rc == 0, bridge_out
    warnings = [line for line in out.splitlines() if "sends wire contract version 1" in line]
    assert len(warnings) == 1 and warnings[0].startswith("[run] WARNING: plant/6 sends"), out
    events = json.loads((tmp_path / "run" / "metrics.json").read_text())["events"]
    v1_events = [e for e in events if e.get("kind") == "wire_v1"]
    assert [(e["role"], e["robot"], e["version"]) for e in v1_events] == [("plant/6", 6, 1)]
    # the emulator of the other robots speaks version 2: no warning about it
    assert "plant/1-2-3-4-5 sends" not in out
