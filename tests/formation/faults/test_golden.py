"""The fault model gives the numbers it gave before it was split into a package (golden.py says what)."""

from __future__ import annotations

import json
from pathlib import Path

from tests.formation.faults import golden

EXPECTED = json.loads((Path(__file__).parent / "golden.json").read_text())


def test_single_links_deliver_at_the_same_times():
    assert golden.link_digest() == EXPECTED["link"]


def test_an_injector_hands_over_in_the_same_order_with_the_same_counters():
    assert golden.injector_digest() == EXPECTED["injector"]


def test_runs_with_faults_count_the_same_messages_and_delays():
    assert golden.run_figures() == EXPECTED["runs"]
