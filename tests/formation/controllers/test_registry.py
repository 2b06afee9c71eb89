"""The law registry: built-in names, ``module:Class`` paths and the ``formation.laws`` entry points;
every way of naming a law that does not exist is a one-line error naming the key."""

from __future__ import annotations

import dataclasses
import sys
import textwrap
import tomllib
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from formation import controllers
from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.controllers import LAWS, FormationLaw, LawError, law_names, make_law, resolve_law
from formation.simulation import simulate

EXAMPLES = Path(__file__).resolve().parents[3] / "examples" / "laws"
PD = "pd_consensus:PdConsensus"


@pytest.fixture
def example_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    resolve_law.cache_clear()
    yield
    resolve_law.cache_clear()
    sys.modules.pop("pd_consensus", None)


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """Write a module into a folder on sys.path; returns a function (name, source) -> None."""
    monkeypatch.syspath_prepend(str(tmp_path))
    resolve_law.cache_clear()
    written = []

    def write(name: str, source: str) -> None:
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
        written.append(name)

    yield write
    resolve_law.cache_clear()
    for name in written:
        sys.modules.pop(name, None)


def test_builtins_resolve_to_their_table_entries():
    for name, entry in LAWS.items():
        assert resolve_law(name) == entry
    assert law_names()[: len(LAWS)] == tuple(LAWS)


def test_module_class_path_resolves_and_instantiates(example_on_path):
    gains_cls, law_cls = resolve_law(PD)
    assert issubclass(law_cls, FormationLaw) and gains_cls is law_cls.Gains
    law = make_law(PD, gains_cls(), kappa=2.0, h=0.01)
    out = law.step(np.array([0.1, -0.2]), np.array([0.0, 0.3]), np.array([0.4, 0.0]), np.zeros(2))
    # (c - k_p e - k_d e') / kappa with the defaults k_p 6, k_d 4
    np.testing.assert_allclose(out.u, [(0.4 - 0.6) / 2, (0.0 + 1.2 - 1.2) / 2], atol=1e-12)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("sokka", "unknown law (known: adfoftsmc, adfoftsmc-paper, dsmc, soca"),
        ("no_such_module_xyz:Law", "no module named 'no_such_module_xyz'"),
        ("json:NoSuchClass", "module 'json' has no 'NoSuchClass'"),
        ("json:JSONDecoder", "is not a FormationLaw subclass"),
        ("json:", "a path is module:Class"),
    ],
)
def test_a_law_that_is_not_there_is_one_line(name, message):
    with pytest.raises(LawError) as err:
        resolve_law(name)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert isinstance(err.value, ScenarioError)  # a BadInput: exit code 2, one line at the CLI


def test_a_law_class_without_frozen_defaulted_gains_is_refused(user_module):
    user_module(
        "bad_laws",
        """
        from dataclasses import dataclass
        from formation.controllers import FormationLaw

        @dataclass
        class Mutable:
            k: float = 1.0

        @dataclass(frozen=True)
        class NoDefault:
            k: float

        class NoGains(FormationLaw):
            def step(self, e, edot, coupling, neighbour_abs_s): ...

        class MutableGains(NoGains):
            Gains = Mutable

        class NoDefaultGains(NoGains):
            Gains = NoDefault
        """,
    )
    for cls, message in (
        ("NoGains", "has no Gains dataclass"),
        ("MutableGains", "must be a frozen dataclass"),
        ("NoDefaultGains", "needs a default for every gain"),
    ):
        with pytest.raises(LawError, match=message):
            resolve_law(f"bad_laws:{cls}")


def test_a_broken_user_module_is_one_line(user_module):
    user_module("broken_law", "raise RuntimeError('the law module itself fails')\n")
    with pytest.raises(LawError) as err:
        resolve_law("broken_law:Law")
    assert "importing 'broken_law' failed: RuntimeError: the law module itself fails" in str(err.value)


def test_entry_point_plugins_are_found_by_name(example_on_path, monkeypatch):
    ep = metadata.EntryPoint(name="pd", value=PD, group=controllers.ENTRY_POINT_GROUP)
    shadow = metadata.EntryPoint(name="soca", value=PD, group=controllers.ENTRY_POINT_GROUP)
    monkeypatch.setattr(controllers.metadata, "entry_points", lambda group: [ep, shadow] if group == ep.group else [])
    controllers.plugins.cache_clear()
    try:
        assert resolve_law("pd")[1].__name__ == "PdConsensus"
        assert "pd" in law_names()
        assert resolve_law("soca") == LAWS["soca"], "a plug-in never shadows a built-in"
    finally:
        controllers.plugins.cache_clear()
        resolve_law.cache_clear()


def _custom(text_controller: str, gains: str = "") -> str:
    base = scenario_mod.load("paper-100hz").to_toml()
    base = base.replace('controller = "adfoftsmc"', f"controller = {text_controller!r}".replace("'", '"'))
    return base + gains


def test_scenario_with_a_plugin_law_and_its_gains_table_round_trips(example_on_path):
    text = _custom(PD, f'\n[gains."{PD}"]\nk_p = 5.0\n')
    s = scenario_mod.parse(tomllib.loads(text), "my.toml")
    assert s.controller == PD and s.gains[PD].k_p == 5.0 and s.gains[PD].k_d == 4.0
    again = scenario_mod.parse(tomllib.loads(s.to_toml()), "my.toml")
    assert again == s


def test_scenario_errors_name_the_key(example_on_path):
    with pytest.raises(ScenarioError, match=r"^my.toml: controller = 'nope:Law': no module named 'nope'"):
        scenario_mod.parse(tomllib.loads(_custom("nope:Law")), "my.toml")
    with pytest.raises(ScenarioError, match=r"my.toml: gains.nope:Law = .*no module named 'nope'"):
        scenario_mod.parse(tomllib.loads(_custom("soca", '\n[gains."nope:Law"]\nk = 1.0\n')), "my.toml")
    with pytest.raises(ScenarioError, match=r"gains.pd_consensus:PdConsensus.k_p = -1.0: must be > 0"):
        scenario_mod.parse(tomllib.loads(_custom(PD, f'\n[gains."{PD}"]\nk_p = -1.0\n')), "my.toml")
    with pytest.raises(ScenarioError, match=r"unknown key"):
        scenario_mod.parse(tomllib.loads(_custom(PD, f'\n[gains."{PD}"]\nk_q = 1.0\n')), "my.toml")


def test_override_to_a_plugin_law_brings_its_default_gains(example_on_path):
    s = scenario_mod.load("paper-100hz").with_overrides(controller=PD)
    assert s.controller == PD and s.gains[PD] == resolve_law(PD)[0]()
    with pytest.raises(ScenarioError, match=r"^--controller 'sokka': unknown law"):
        s.with_overrides(controller="sokka")


def test_example_law_with_default_gains_is_soca_number_for_number(example_on_path):
    """The plug-in path changes nothing: the example with feed-forward 1 and no clip is SOCA's algebra."""
    base = scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0)
    soca = base.with_overrides(controller="soca")
    pd = base.with_overrides(controller=PD)
    pd = dataclasses.replace(pd, gains={**pd.gains, PD: resolve_law(PD)[0](k_p=soca.gains["soca"].k_p)})
    a, b = simulate(soca), simulate(pd)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.metrics()["indices"] == b.metrics()["indices"]
    # and without the feed-forward it is a different (worse-tracking) law: the test can tell them apart
    lag = dataclasses.replace(pd, gains={**pd.gains, PD: resolve_law(PD)[0](feedforward=0.0)})
    assert not np.array_equal(simulate(lag).states, a.states)
