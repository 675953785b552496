"""Fixture parameters (paper 001, Table 1): validation with messages naming the value and the limit."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from twinscope.fixtures import (
    SIGMA7,
    AttractiveParams,
    CapsulePoi,
    ConstantScale,
    DeviceLimits,
    FixtureParameterError,
    GripperWallParams,
    LorentzianScale,
    PassivitySettings,
    PathParams,
    PipelineConfig,
    PolynomialCurve,
    RepulsiveParams,
    SineCurve,
    SplineCurve,
    TableScale,
    WorkspaceLimitParams,
)
from twinscope.twin.device import load_device
from twinscope.twin.errors import TwinscopeError


def _af(**overrides: object) -> AttractiveParams:
    return AttractiveParams(**{"T_world_af": np.eye(4), "td_af": 0.008, "rd_af": 0.35, **overrides})


def _rf(**overrides: object) -> RepulsiveParams:
    return RepulsiveParams(**{"T_world_rf": np.eye(4), "dim_rf": (0.16, 0.12, 0.02), "pd_rf": 0.004, **overrides})


def test_errors_belong_to_the_project_hierarchy() -> None:
    assert issubclass(FixtureParameterError, TwinscopeError)


SIGMA7_FILE = Path(__file__).resolve().parents[1] / "assets" / "devices" / "sigma7.toml"


@pytest.mark.parametrize(
    ("build", "value", "key"),
    [
        (lambda: _af(stiffness=4000.5), "4000.5", "rendering.max_linear_stiffness"),
        (lambda: _af(damping=31.0), "31.0", "rendering.max_linear_damping"),
        (lambda: _rf(stiffness=5000.0), "5000.0", "rendering.max_linear_stiffness"),
        (lambda: _rf(damping=30.01), "30.01", "rendering.max_linear_damping"),
        (lambda: WorkspaceLimitParams(normal=(0, 0, 1), offset=0.0, stiffness=4001.0), "4001.0", "rendering.max_linear_stiffness"),
        (lambda: _af(rotational_stiffness=1.5), "1.5", "rendering.max_angular_stiffness"),
        (lambda: _af(rotational_damping=0.08), "0.08", "rendering.max_angular_damping"),
        (lambda: GripperWallParams(angle=0.17, force=9.0, width=0.02), "9.0", "grip.force_limit"),
    ],
)
def test_values_above_the_device_limits_are_rejected_naming_value_and_limit(build, value: str, key: str) -> None:
    table, name = key.split(".")
    limit = tomllib.loads(SIGMA7_FILE.read_text())[table][name]  # the device file is the one source of the limit
    with pytest.raises(FixtureParameterError) as info:
        build()
    message = str(info.value)
    assert f"got {value}" in message and f", {limit!r}]" in message
    assert f"{limit!r} " in message and f"is the limit of the device in sigma7.toml [{key}]" in message


def test_the_fixture_limits_are_the_device_files() -> None:
    data = tomllib.loads(SIGMA7_FILE.read_text())
    assert SIGMA7.max_force == data["translation"]["force_limit"] and SIGMA7.max_torque == data["rotation"]["torque_limit"]
    assert SIGMA7.max_gripper_force == data["grip"]["force_limit"]
    for name, value in data["rendering"].items():
        assert getattr(SIGMA7, name) == value
    assert DeviceLimits.of(load_device("sigma7")) == SIGMA7


def test_the_limits_themselves_are_accepted() -> None:
    af = _af(stiffness=4000.0, damping=30.0, rotational_stiffness=1.0, rotational_damping=0.07)
    assert af.stiffness == 4000.0
    assert _rf(stiffness=4000.0, damping=30.0).damping == 30.0


@pytest.mark.parametrize(
    ("build", "fragment"),
    [
        (lambda: _af(td_af=-0.001), "AttractiveParams.td_af"),
        (lambda: _af(rd_af=4.0), "AttractiveParams.rd_af"),
        (lambda: _af(stiffness=float("nan")), "finite"),
        (lambda: _af(T_world_af=np.eye(3)), "4x4"),
        (lambda: _af(T_world_af=np.diag([1.0, 2.0, 1.0, 1.0])), "not a rigid transform"),
        (lambda: _af(s_f=lambda d: 1.0), "LorentzianScale"),
        (lambda: _af(poi=""), "frame name"),
        (lambda: _af(damping_ramp=0.0), "damping_ramp"),
        (lambda: _rf(dim_rf=(0.1, 0.1)), "3 edge lengths"),
        (lambda: _rf(dim_rf=(0.1, -0.1, 0.1)), "dim_rf"),
        (lambda: _rf(pd_rf=0.0), "pd_rf"),
        (lambda: _rf(pd_rf=0.011), "half the smallest edge"),
        (lambda: _rf(pois=()), "at least one POI"),
        (lambda: CapsulePoi(frame="shaft_base", length=0.0, radius=0.005), "CapsulePoi.length"),
        (lambda: WorkspaceLimitParams(normal=(0, 0, 0), offset=0.0), "non-zero"),
        (lambda: GripperWallParams(angle=0.17, force=1.0, width=0.0), "width"),
        (lambda: LorentzianScale(half_distance=-1.0), "half_distance"),
        (lambda: ConstantScale(value=1.5), "ConstantScale.value"),
        (lambda: TableScale(distances=(0.0, 0.01, 0.01), scales=(1.0, 0.5, 0.2)), "strictly increasing"),
        (lambda: TableScale(distances=(0.0, 0.01), scales=(1.0,)), "TableScale.scales needs one scale per distance"),
        (lambda: TableScale(distances=(-0.01, 0.01), scales=(1.0, 0.5)), "TableScale.distances must be 2 finite numbers >= 0.0 m"),
        (lambda: SineCurve(x_start=0.3, x_end=0.3, y_center=0.0, amplitude=0.01, periods=1.0, z=0.2), "x_end"),
        (lambda: PolynomialCurve(coefficients=((0.3,), (0.1,), (0.2,))), "single point"),
        (lambda: SplineCurve(waypoints=((0, 0, 0), (0, 0, 0), (1, 0, 0))), "repeat"),
        (lambda: PathParams(curve="sine", td_af=0.001), "PathParams.curve"),
        (lambda: PassivitySettings(pairing="average"), "valid pairings are: held, naive"),
        (lambda: PipelineConfig(R_device_world=np.diag([1.0, 1.0, -1.0])), "not a rotation"),
        (lambda: PipelineConfig(fade_time_constant=0.0), "fade_time_constant"),
        (lambda: PipelineConfig(force_scale=-1.0), "force_scale"),
        (lambda: PipelineConfig(passivity=PassivitySettings(alpha_max_linear=30.0)), "below the device's maximum damping"),
        (lambda: dataclasses.replace(SIGMA7, max_force=0.0), "DeviceLimits.max_force must be a finite number > 0.0 N"),
    ],
)
def test_invalid_parameters_are_rejected_with_a_message_naming_them(build, fragment: str) -> None:
    with pytest.raises(FixtureParameterError) as info:
        build()
    assert fragment in str(info.value)


def test_poses_are_copied_read_only() -> None:
    T = np.eye(4)
    af = _af(T_world_af=T)
    T[0, 3] = 1.0
    assert af.T_world_af[0, 3] == 0.0
    with pytest.raises(ValueError):
        af.T_world_af[0, 3] = 2.0


def test_workspace_normal_is_normalised() -> None:
    ws = WorkspaceLimitParams(normal=(0.0, 0.0, 2.0), offset=0.1)
    assert ws.normal == (0.0, 0.0, 1.0)
