"""CHAIN.yaml: the schema's good cases and every validation error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imututorial.errors import DataFormatError, DataNotFoundError
from imututorial.io.chain import chain_from_dict, read_chain

ARM = """\
version: 1
segments:
  - name: forearm
    parent: upper_arm
    length_m: 0.265
    unit: fa
    joint: {type: hinge, axis: [0, 1, 0]}
  - name: upper_arm
    length_m: 0.28
    unit: ua
    placement:
      q_segment_sensor: [0.7071067811865476, 0, 0, 0.7071067811865476]
  - name: hand
    parent: forearm
"""


def _seg(**kw):
    return {"name": "a", **kw}


def test_arm_chain(tmp_path: Path) -> None:
    path = tmp_path / "CHAIN.yaml"
    path.write_text(ARM)
    chain = read_chain(path)
    assert list(chain.segments) == ["upper_arm", "forearm", "hand"]  # parents first
    assert chain.roots == ("upper_arm",)
    assert chain.units == {"upper_arm": "ua", "forearm": "fa"}
    ua, fa, hand = (chain.segments[n] for n in ("upper_arm", "forearm", "hand"))
    assert ua.joint.type == "free" and fa.joint.type == "hinge" and hand.joint.type == "spherical"
    assert fa.joint.axes == ((0.0, 1.0, 0.0),)
    np.testing.assert_allclose(ua.R_segment_sensor @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(ua.axis_segment, [0, 0, -1])
    assert hand.unit is None and hand.length_m is None


def test_rotation_matrix_and_sensor_axis() -> None:
    chain = chain_from_dict(
        {
            "segments": [
                _seg(
                    unit="u",
                    length_m=1,
                    placement={"R_segment_sensor": np.eye(3).tolist(), "axis": [2, 0, 0]},
                ),
                {"name": "b", "parent": "a", "unit": "v", "placement": {"axis_sensor": [0, 3, 0]}},
            ]
        }
    )
    np.testing.assert_allclose(chain.segments["a"].axis_segment, [1, 0, 0])
    np.testing.assert_allclose(chain.segments["b"].axis_sensor, [0, 1, 0])


@pytest.mark.parametrize(
    ("doc", "field", "words"),
    [
        ({"segments": []}, "segments", "empty"),
        ({"segments": [_seg()], "extra": 1}, "(top level)", "unknown key"),
        ({"version": 2, "segments": [_seg()]}, "version", "version 1"),
        ({"segments": [_seg(lenght_m=1)]}, "segments[0]", "unknown key(s) ['lenght_m']"),
        ({"segments": [{"name": "a b"}]}, "segments[0].name", "expected a name"),
        ({"segments": [_seg(), _seg()]}, "segments[1].name", "appears twice"),
        ({"segments": [_seg(parent="x")]}, "segments[0].parent", "'x' is not a segment"),
        (
            {"segments": [_seg(parent="b"), {"name": "b", "parent": "a"}]},
            "segments",
            "form a cycle",
        ),
        ({"segments": [_seg(length_m=-1)]}, "segments[0].length_m", "positive length"),
        ({"segments": [_seg(length_m="1m")]}, "segments[0].length_m", "positive length"),
        (
            {"segments": [_seg(unit="u"), {"name": "b", "unit": "u"}]},
            "segments[1].unit",
            "already sits on 'a'",
        ),
        (
            {"segments": [_seg(placement={"axis": [0, 0, 1]})]},
            "segments[0].placement",
            "needs a unit",
        ),
        (
            {"segments": [_seg(unit="u", placement={"q_segment_sensor": [2, 0, 0, 0]})]},
            "segments[0].placement.q_segment_sensor",
            "unit quaternion",
        ),
        (
            {"segments": [_seg(unit="u", placement={"R_segment_sensor": [[1, 0, 0], [0, 1, 0]]})]},
            "segments[0].placement.R_segment_sensor",
            "3×3 rotation",
        ),
        (
            {"segments": [_seg(unit="u", placement={"R_segment_sensor": (-np.eye(3)).tolist()})]},
            "segments[0].placement.R_segment_sensor",
            "3×3 rotation",
        ),
        (
            {"segments": [_seg(unit="u", placement={"axis": [0, 0, 0]})]},
            "segments[0].placement.axis",
            "non-zero",
        ),
        ({"segments": [_seg(joint={"type": "ball"})]}, "segments[0].joint.type", "hinge"),
        ({"segments": [_seg(joint={"type": "hinge"})]}, "segments[0].joint.axis", "missing"),
        (
            {"segments": [_seg(joint={"type": "universal", "axes": [[1, 0, 0], [2, 0, 0]]})]},
            "segments[0].joint.axes",
            "parallel",
        ),
        (
            {"segments": [_seg(joint={"type": "spherical", "axes": [[1, 0, 0], [0, 1, 0]]})]},
            "segments[0].joint.axes",
            "three axes",
        ),
        (
            {"segments": [_seg(unit="u", placement={"position_m": [0, 1]})]},
            "segments[0].placement.position_m",
            "3 numbers",
        ),
        (
            {"segments": [_seg(joint={"type": "spherical", "axis": [1, 0, 0]})]},
            "segments[0].joint",
            "takes no axis",
        ),
    ],
)
def test_schema_errors(doc, field, words) -> None:
    with pytest.raises(DataFormatError) as exc:
        chain_from_dict(doc, "CHAIN.yaml")
    assert exc.value.field == field, str(exc.value)
    assert words in str(exc.value) and "CHAIN.yaml" in str(exc.value)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError):
        read_chain(tmp_path / "none.yaml")
    path = tmp_path / "bad.yaml"
    path.write_text("segments: [a, b\n")
    with pytest.raises(DataFormatError, match="not a readable YAML"):
        read_chain(path)
    path.write_text("- just a list\n")
    with pytest.raises(DataFormatError, match="expected a mapping"):
        read_chain(path)


def test_fixed_root_spherical_axes_and_unit_position() -> None:
    chain = chain_from_dict(
        {
            "segments": [
                {"name": "trunk", "joint": {"type": "fixed"}},
                {
                    "name": "arm",
                    "parent": "trunk",
                    "unit": "u",
                    "length_m": 0.3,
                    "placement": {"position_m": [0.0, 0.05, -0.15]},
                    "joint": {"type": "spherical", "axes": [[0, -1, 0], [1, 0, 0], [0, 0, -2]]},
                },
            ]
        }
    )
    trunk, arm = chain.segments["trunk"], chain.segments["arm"]
    assert trunk.joint.type == "fixed" and trunk.position_m is None
    assert arm.joint.axes == ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
    np.testing.assert_array_equal(arm.position_m, [0.0, 0.05, -0.15])
    with pytest.raises(DataFormatError, match="coplanar"):
        chain_from_dict(
            {
                "segments": [
                    _seg(joint={"type": "spherical", "axes": [[1, 0, 0], [0, 1, 0], [1, 1, 0]]})
                ]
            }
        )
