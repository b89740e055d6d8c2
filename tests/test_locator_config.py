"""Locator configuration as data: the schema derived from LocatorConfig, the documented keys, the
reference file, errors, precedence, and the effective configuration in every result."""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from pathlib import Path

import pytest
import yaml
from pydantic import ValidationError

from forktrack.cli import main
from forktrack.errors import ConfigError, ScenarioError
from forktrack.estimation import LocatorConfig
from forktrack.estimation.robust import RobustConfig
from forktrack.locator_config import (
    VEHICLE_TO_LOCATOR,
    apply_section,
    config_dict,
    load_locator_file,
    locator_config_for,
    section_model,
    vehicle_geometry,
)
from forktrack.scenario import load_scenario, scenario_path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "locator-config.md"
EXAMPLE = ROOT / "docs" / "examples" / "locator.yaml"


def _all_fields() -> dict[str, object]:
    """Every key of a locator mapping → its default (robust.* for RobustConfig's)."""
    out: dict[str, object] = {
        f.name: getattr(LocatorConfig(), f.name) for f in dataclasses.fields(LocatorConfig)
    }
    robust = LocatorConfig().robust  # the locator's robust defaults (tuned, docs/tuning.md)
    out.update({f"robust.{f.name}": getattr(robust, f.name) for f in dataclasses.fields(RobustConfig)})
    return out


def test_document_lists_every_field_with_its_default():
    documented = {}
    for line in DOC.read_text().splitlines():
        if line.startswith("| `"):  # | key | type | unit | default | meaning |
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            documented[cells[0].strip("`")] = cells[3]
    fields = _all_fields()
    assert set(fields) - set(documented) == set(), "LocatorConfig/RobustConfig fields missing from the doc"
    assert set(documented) - set(fields) == set(), "the doc lists keys that are not fields"
    for key, value in fields.items():
        if dataclasses.is_dataclass(value):
            continue
        doc_value = yaml.safe_load(documented[key])
        want = list(value) if isinstance(value, tuple) else value
        assert doc_value == want, f"{key}: documented default {documented[key]!r}, dataclass {value!r}"


def test_reference_file_loads_to_the_defaults_and_names_every_key():
    section = load_locator_file(EXAMPLE)
    assert apply_section(LocatorConfig(), section) == LocatorConfig()
    text = EXAMPLE.read_text()
    for key in _all_fields():
        name = key.rsplit(".", 1)[-1]
        assert re.search(rf"^\s*#?\s*{name}:", text, re.M), f"{key} is not in {EXAMPLE.name}"


@dataclasses.dataclass(frozen=True)
class Inner:
    k: int = 3


@dataclasses.dataclass(frozen=True)
class Outer:
    """A stand-in for a LocatorConfig that grew fields: they are keys without any other edit."""

    sigma_m: float = 0.5
    arm_m: tuple[float, float] = (0.0, 1.0)
    inner: Inner = dataclasses.field(default_factory=Inner)


def test_keys_come_from_the_dataclass_itself():
    model = section_model(Outer)
    m = model.model_validate({"sigma_m": 2, "inner": {"k": 4}})
    assert (m.sigma_m, m.arm_m, m.inner.k) == (2.0, (0.0, 1.0), 4)
    for bad in ({"other": 1}, {"inner": {"j": 1}}, {"sigma_m": float("inf")}, {"arm_m": [1.0]}):
        with pytest.raises(ValidationError):
            model.model_validate(bad)
    assert set(typing.get_type_hints(LocatorConfig)) == set(section_model(LocatorConfig).model_fields)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("rang_sigma_m: 0.2\n", "locator.rang_sigma_m: unknown key"),
        ("robust:\n  huber: 1\n", "locator.robust.huber: unknown key"),
        ("range_sigma_m: -0.1\n", "locator.range_sigma_m: must be > 0, got -0.1"),
        ("robust:\n  loo_min_ranges: 2\n", "locator.robust.loo_min_ranges: must be >= 3, got 2"),
        ("tol: .nan\n", "locator.tol: Input should be a finite number"),
        ("max_iter: many\n", "locator.max_iter: Input should be a valid integer"),
        ("flow_lever_arm_m: [1.0]\n", "locator.flow_lever_arm_m[1]: too few values"),
        ("- 1\n", "locator: the locator configuration must be a mapping"),
        ("a: [\n", "line 2: invalid YAML"),
    ],
)
def test_bad_files_name_file_and_field(tmp_path, text, message):
    (tmp_path / "loc.yaml").write_text(text)
    with pytest.raises(ConfigError) as err:
        load_locator_file(tmp_path / "loc.yaml")
    assert str(err.value).startswith(str(tmp_path / "loc.yaml") + ": ") and message in str(err.value)


def _scenario_with(tmp_path, locator=None, **vehicle) -> Path:
    data = yaml.safe_load(scenario_path("scenario-b").read_text())
    data["vehicle"].update(vehicle)
    if locator is not None:
        data["locator"] = locator
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "s.yaml"


def test_scenario_adapter_carries_vehicle_geometry_under_the_locator_keys(tmp_path):
    vehicle = {"tag_height_m": 1.2, "flow_lever_arm_m": [0.2, 0.8], "tag_lever_arm_m": [0.3, -0.1],
               "imu_lever_arm_m": [0.5, 0.0]}  # fmt: skip
    p = _scenario_with(tmp_path, {"range_sigma_m": 0.25, "robust": {"huber_k": 1.5}}, **vehicle)
    scn = load_scenario(p, check_route=False).scenario
    cfg = locator_config_for(scn)
    assert (cfg.tag_z_m, cfg.flow_lever_arm_m, cfg.range_sigma_m) == (1.2, (0.2, 0.8), 0.25)
    assert cfg.robust == dataclasses.replace(LocatorConfig().robust, huber_k=1.5)
    geometry = vehicle_geometry(scn.vehicle)
    assert geometry["tag_lever_arm_m"] == (0.3, -0.1) and geometry["imu_lever_arm_m"] == (0.5, 0.0)
    for target, value in geometry.items():  # every geometry field the filter has is carried
        if target in {f.name for f in dataclasses.fields(LocatorConfig)}:
            assert getattr(cfg, target) == value, target
    assert set(VEHICLE_TO_LOCATOR) <= set(type(scn.vehicle).model_fields)
    # an explicit locator key wins over the vehicle (a mis-specified geometry, on purpose)
    p = _scenario_with(tmp_path, {"tag_z_m": 2.0}, tag_height_m=1.2)
    assert locator_config_for(load_scenario(p, check_route=False).scenario).tag_z_m == 2.0


def test_scenario_locator_errors(tmp_path):
    cases = [({"jerk": 1}, "locator.jerk: unknown key"),
             ({"robust": {"cauchy_c": 0}}, "locator.robust.cauchy_c: must be > 0")]  # fmt: skip
    for locator, message in cases:
        p = _scenario_with(tmp_path, locator)
        with pytest.raises(ScenarioError, match=re.escape(f"{p}: {message}")):
            load_scenario(p, check_route=False)


def test_campaign_uses_and_records_the_scenario_locator(tmp_path):
    p = _scenario_with(tmp_path, {"tag_z_m": 0.0, "range_sigma_m": 0.3})
    assert main(["campaign", str(p), "--runs", "1", "--configs", "uwb", "--workers", "1",
                 "--out", str(tmp_path / "c")]) == 0  # fmt: skip
    s = json.loads((tmp_path / "c" / "summary.json").read_text())["scenarios"]["scenario-b"]
    assert s["locator"] == config_dict(dataclasses.replace(LocatorConfig(), tag_z_m=0.0, range_sigma_m=0.3))
    assert main(["campaign", "scenario-b", "--runs", "1", "--configs", "uwb", "--workers", "1",
                 "--out", str(tmp_path / "d")]) == 0  # fmt: skip
    d = json.loads((tmp_path / "d" / "summary.json").read_text())["scenarios"]["scenario-b"]
    assert d["locator"]["tag_z_m"] == 1.5
    # the 1.5 m error in the assumed tag height (anchors at 3 m: a vertical offset of 3 m instead of
    # 1.5) shows in the errors (same streams: same seed, same route; 0.081 vs 0.063 m)
    assert s["configs"]["uwb"]["rmse_m"] > 1.2 * d["configs"]["uwb"]["rmse_m"]


@pytest.fixture(scope="module")
def run_b(tmp_path_factory):
    d = tmp_path_factory.mktemp("run") / "b"
    assert main(["simulate", "scenario-b", "--seed", "4", "--out", str(d)]) == 0
    return d


def test_locate_precedence_and_effective_config(run_b, tmp_path, capsys):
    (tmp_path / "loc.yaml").write_text(
        "locator:\n  range_sigma_m: 0.2\n  tag_z_m: 1.4\n  robust: {huber_k: 1.8}\n"
    )
    assert (
        main(
            [
                "locate",
                str(run_b),
                "--locator-config",
                str(tmp_path / "loc.yaml"),
                "--out",
                str(tmp_path / "a"),
            ]
        )
        == 0
    )
    got = json.loads((tmp_path / "a" / "locate.json").read_text())["locator"]
    assert (got["range_sigma_m"], got["tag_z_m"], got["robust"]["huber_k"]) == (0.2, 1.4, 1.8)
    assert got["flow_lever_arm_m"] == [0.0, 1.0]  # from the run's meta.json
    assert got["jerk_sigma"] == LocatorConfig().jerk_sigma  # defaults below
    assert main(["locate", str(run_b), "--locator-config", str(tmp_path / "loc.yaml"), "--tag-z", "1.6",
                 "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    assert json.loads((tmp_path / "b" / "locate.json").read_text())["locator"]["tag_z_m"] == 1.6  # CLI wins
    # logs without a scenario: the file may give the tag height
    logs = ["--ranges", str(run_b / "ranges.csv"), "--anchors", str(run_b / "anchors.csv")]
    assert (
        main(["locate", *logs, "--locator-config", str(tmp_path / "loc.yaml"), "--out", str(tmp_path / "c")])
        == 0
    )
    (tmp_path / "bad.yaml").write_text("range_sigma: 0.2\n")
    assert (
        main(
            [
                "locate",
                str(run_b),
                "--locator-config",
                str(tmp_path / "bad.yaml"),
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 2
    )
    assert "bad.yaml: locator.range_sigma: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_ros_pipeline_precedence(run_b, tmp_path):
    from forktrack.ros.pipeline import Pipeline, Settings

    (tmp_path / "loc.yaml").write_text("range_sigma_m: 0.3\nflow_lever_arm_m: [0.1, 0.9]\n")
    s = Settings(
        anchors_csv=str(run_b / "anchors.csv"), locator_config=str(tmp_path / "loc.yaml"), tag_z_m=1.7
    )
    pipe = Pipeline(s)
    pipe.meta = {"tag_z_m": 1.5, "flow_lever_arm_m": [0.0, 1.0]}
    cfg = pipe.make_locator().cfg
    assert (cfg.range_sigma_m, cfg.tag_z_m, cfg.flow_lever_arm_m, cfg.unknown_anchor) == (
        0.3,
        1.7,
        (0.1, 0.9),
        "skip",
    )
    (tmp_path / "bad.yaml").write_text("robust: {gate_probability: 2}\n")
    with pytest.raises(ConfigError, match=re.escape("locator.robust.gate_probability: must be in")):
        Pipeline(Settings(locator_config=str(tmp_path / "bad.yaml")))


def test_ros_node_option_reaches_the_settings(tmp_path):
    from forktrack.ros.node import build_parser, settings_from

    args = build_parser().parse_args(["--locator-config", str(tmp_path / "l.yaml"), "--tag-z", "1.2"])
    settings, _ = settings_from(args, {})
    assert settings.locator_config == str(tmp_path / "l.yaml") and settings.tag_z_m == 1.2
    settings, _ = settings_from(build_parser().parse_args([]), {"locator_config": "from-param.yaml"})
    assert settings.locator_config == "from-param.yaml"  # also the private ROS param ~locator_config
