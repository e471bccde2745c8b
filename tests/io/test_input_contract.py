"""The input contract (imututorial.io.contract): each finding on synthetic streams, and none on
the real recordings (the authors' UpS1, every BROAD trial, the twin's sessions)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from imututorial.errors import DataFormatError
from imututorial.io import contract
from imututorial.io.validation import DataRepairWarning
from imututorial.rotations import quaternion as quat
from tests.conftest import SHARED_DIR

RATE = 100.0


def _unit(seconds: float = 4.0, seed: int = 0, axis: int = 0) -> dict[str, np.ndarray]:
    """A unit at rest for 1 s, then swinging by ±60° about sensor axis ``axis``, with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * RATE)) / RATE
    moving = t >= 1.0
    theta = np.where(moving, 0.5 * math.radians(60) * (1 - np.cos(math.pi * (t - 1.0))), 0.0)
    rate = np.where(moving, 0.5 * math.radians(60) * math.pi * np.sin(math.pi * (t - 1.0)), 0.0)
    q = np.zeros((t.size, 4))
    q[:, 0], q[:, 1 + axis] = np.cos(theta / 2), np.sin(theta / 2)
    w = np.zeros((t.size, 3))
    w[:, axis] = rate
    m_w = 40.0 * np.array([0.0, math.cos(math.radians(60)), -math.sin(math.radians(60))])
    n = t.size
    return {
        "time": t,
        "acc": quat.rotate(quat.conjugate(q), [0.0, 0.0, 9.81])
        + 0.02 * rng.standard_normal((n, 3)),
        "gyro": w + 0.002 * rng.standard_normal((n, 3)),
        "mag": quat.rotate(quat.conjugate(q), m_w) + 0.1 * rng.standard_normal((n, 3)),
    }


def _kinds(u: dict, **kw) -> list[str]:
    found = contract.check_units("u", u["acc"], u["gyro"])
    found += contract.check_unit("u", time=u["time"], acc=u["acc"], gyro=u["gyro"],
                                 mag=u.get("mag"), **kw)  # fmt: skip
    return [f.kind for f in found]


def test_a_clean_unit_keeps_the_contract() -> None:
    assert _kinds(_unit()) == []
    u = _unit()
    assert contract.check_time("u", u["time"], RATE) == []


def test_accelerometer_units() -> None:
    u = _unit()
    assert _kinds({**u, "acc": u["acc"] / 9.81}) == ["acc_in_g"]
    (f,) = contract.check_units("u", u["acc"] * 1000, u["gyro"], {"acc": "u_acc_x..z"})
    assert f.kind == "acc_norm" and f.column == "u_acc_x..z" and "looks like g" not in f.problem
    assert _kinds({**u, "acc": np.zeros_like(u["acc"])})[0] == "acc_norm"


def test_gyroscope_in_deg_per_s_is_a_unit_error_not_spikes() -> None:
    u = _unit()
    (f,) = contract.check_units("u", u["acc"], np.degrees(u["gyro"]))
    assert f.kind == "gyro_in_deg_s" and "looks like deg/s" in f.problem
    spiky = u["gyro"].copy()
    spiky[[150, 250], 1] = 1e6  # two transmission errors: left to the range repair
    assert contract.check_units("u", u["acc"], spiky) == []


def test_a_gap_in_time_is_found_from_the_time_stamps() -> None:
    u = _unit()
    keep = np.r_[0:200, 300 : u["time"].size]
    (f,) = contract.check_time("u", u["time"][keep], RATE)
    assert f.kind == "time_gap" and f.rows == (200,)
    assert "100 row(s) missing" in f.problem and "after 0-based row 199" in f.problem
    # rows the driver kept as drops account for their time: no gap
    rows = np.r_[0:200, 203 : u["time"].size]
    assert contract.check_time("u", u["time"][rows], RATE, rows=rows) == []
    # one lost sample is a gap; a clock that jitters by a quarter step is not
    assert contract.check_time("u", np.delete(u["time"], 50), RATE)[0].rows == (50,)
    jitter = u["time"] + 0.25 / RATE * np.random.default_rng(1).uniform(-1, 1, u["time"].size)
    assert contract.check_time("u", np.sort(jitter), RATE) == []


def test_zero_magnetometer_names_the_rows() -> None:
    u = _unit()
    mag = u["mag"].copy()
    mag[10:13] = 0.0
    (f,) = contract.check_unit(
        "u", time=u["time"], acc=u["acc"], gyro=u["gyro"], mag=mag, columns={"mag": "u_mag"}
    )
    assert f.kind == "mag_zero" and f.column == "u_mag" and f.rows == (10, 11, 12)
    assert "3 row(s) (0-based rows 10, 11, 12)" in f.problem
    assert _kinds({**u, "mag": np.zeros_like(mag)}) == ["mag_zero"]


def test_frozen_magnetometer_while_the_unit_turns() -> None:
    u = _unit()
    mag = u["mag"].copy()
    mag[150:] = mag[150]
    assert _kinds({**u, "mag": mag}) == ["mag_frozen"]
    # frozen during the rest only: the unit did not turn, a quantised field may repeat
    still = u["mag"].copy()
    still[10:90] = still[10]
    assert _kinds({**u, "mag": still}) == []


def test_a_turn_about_the_frozen_vector_leaves_it_unchanged() -> None:
    """Noise-free data turning about the vertical: the accelerometer stays, rightly."""
    u = _unit(axis=2)
    u["acc"] = np.tile([0.0, 0.0, 9.81], (u["time"].size, 1))
    u["gyro"] = u["gyro"] - u["gyro"] * [1, 1, 0]  # no noise across the vertical
    assert _kinds(u) == []


def test_frozen_accelerometer_and_gyroscope() -> None:
    u = _unit()
    acc = u["acc"].copy()
    acc[120:] = acc[120]
    assert _kinds({**u, "acc": acc}) == ["acc_frozen"]
    gyro = u["gyro"].copy()
    gyro[120:] = 0.0  # a gyroscope that stopped while the accelerometer tilts
    assert _kinds({**u, "gyro": gyro}) == ["gyro_frozen"]
    # a noise-free gyroscope at rest is zero, and the accelerometer does not move: fine
    rest = _unit(seconds=1.0)
    rest["gyro"] = np.zeros_like(rest["gyro"])
    assert _kinds(rest) == []


def test_a_finding_ends_in_one_error_naming_file_and_column(tmp_path: Path) -> None:
    u = _unit()
    found = contract.check_units("ua", u["acc"] / 9.81, u["gyro"], {"acc": "ua_acc_x..z"})
    with pytest.raises(DataFormatError) as exc:
        contract.raise_first(tmp_path / "mine.csv", found, {"acc_in_g": "declare it"})
    msg = str(exc.value)
    assert exc.value.field == "ua_acc_x..z" and "mine.csv" in msg and "(declare it)" in msg
    assert "\n" not in msg and "np.float64" not in msg
    contract.raise_first(tmp_path / "mine.csv", [])  # nothing found: nothing raised


def test_a_recording_shorter_than_its_rest() -> None:
    t = np.arange(50) / RATE
    with pytest.raises(DataFormatError, match=r"lasts 0\.5 s \(50 rows at 100 Hz\)"):
        contract.check_duration("mine.csv", t, 1 / RATE, 1.0, "the 1 s rest")
    contract.check_duration("mine.csv", np.arange(100) / RATE, 1 / RATE, 1.0, "the 1 s rest")


def test_thresholds_are_physical() -> None:
    assert contract.TURN_DEG == 20.0 and contract.FROZEN_RUN_S == 0.5


# ------------------------------------------------------------------ real recordings: no finding
def _no_repair_warning(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn()
    assert not [w for w in caught if issubclass(w.category, DataRepairWarning)]
    return out


def test_the_authors_static_session_keeps_the_contract() -> None:
    from imututorial.io.recording import read_session

    path = SHARED_DIR / "data" / "UpS1.mat"
    if not path.is_file():
        pytest.skip("../shared/data/UpS1.mat not available")
    assert _no_repair_warning(lambda: read_session(path)).repairs == ()


def test_every_broad_trial_keeps_the_contract() -> None:
    from imututorial.pipelines.broad import list_trials, read_trial

    root = SHARED_DIR / "datasets" / "broad"
    if not root.is_dir():
        pytest.skip("../shared/datasets/broad not available")
    paths = list_trials(root)
    assert len(paths) == 30
    for p in paths:
        _no_repair_warning(lambda p=p: read_trial(p))


@pytest.mark.parametrize("name", ["default", "noise-free", "realistic"])
def test_the_twins_sessions_keep_the_contract(name: str) -> None:
    import dataclasses

    from imututorial.pipelines.budget import SHORT_RECORDING
    from imututorial.pipelines.population import memory_dataset
    from imututorial.twin import TwinConfig, profile

    cfg = TwinConfig() if name == "default" else profile(name)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, **SHORT_RECORDING))
    data = _no_repair_warning(lambda: memory_dataset(cfg))
    for s in (data.static, data.calibration, data.analysis):
        assert s.repairs == ()
