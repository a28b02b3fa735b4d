"""Scene usage: traced direction pairs on the MERL grid, file round trip, plot, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from brdf.errors import DataFormatError, InvalidParameterError, UnknownNameError
from brdf.merl import half_diff_angles
from cli import main
from scenes.mitsuba.usage import accumulate_pairs, compute_usage, read_usage, write_usage

SMALL = {"resolution": (24, 24), "rays_per_pixel": 2, "light_samples": 4}

SCENE_XML = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="30"/>
    <transform name="to_world"><lookat origin="0,0,4.2" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film>
  </sensor>
  <shape type="sphere" id="ball"><bsdf type="diffuse"/></shape>
  <shape type="rectangle" id="wall">
    <transform name="to_world"><scale value="5"/><translate value="0,0,-2"/></transform>
    <bsdf type="diffuse"/>
  </shape>
  <emitter type="point"><point name="position" x="2" y="2" z="3"/><rgb name="intensity" value="10"/></emitter>
</scene>
"""


@pytest.fixture(scope="module")
def grazing():
    return compute_usage("grazing", keep_pairs=True, **SMALL)


def test_compute_usage_normalised_grey_and_deterministic(grazing):
    assert grazing.usage.shape == (90, 90, 180)
    assert np.all(grazing.usage >= 0)
    assert grazing.usage.sum() == pytest.approx(1.0, abs=1e-12)
    assert grazing.error_weights.sum() == pytest.approx(1.0, abs=1e-12)
    assert grazing.lights_grey
    again = compute_usage("grazing", keep_pairs=True, **SMALL)
    np.testing.assert_array_equal(again.usage, grazing.usage)
    other = compute_usage("grazing", seed=1, **SMALL)
    assert not np.array_equal(other.usage, grazing.usage)


def test_compute_usage_pairs_accumulate_to_grid(grazing):
    assert grazing.pair_weights.sum() == pytest.approx(1.0)
    assert np.all(grazing.wi[:, 2] > 0) and np.all(grazing.wo[:, 2] > 0)
    np.testing.assert_allclose(
        accumulate_pairs(grazing.wi, grazing.wo, grazing.pair_weights), grazing.usage, atol=1e-15
    )


def test_compute_usage_grazing_geometry(grazing):
    # One directional light from (1, 0.1, -0.35) and a camera on +z: 2 theta_d is the angle
    # between view and light, about 109 degrees (within the 30 degree field of view).
    light = np.array([1.0, 0.1, -0.35]) / np.linalg.norm([1.0, 0.1, -0.35])
    _, _, theta_d, _ = half_diff_angles(grazing.wi, grazing.wo)
    expected = np.degrees(np.arccos(light[2])) / 2
    spread = np.abs(np.degrees(theta_d) - expected)
    assert np.sum(grazing.pair_weights[spread < 8.0]) > 0.999
    # the crescent: light and view both far from the normal for most of the contribution
    assert np.sum(grazing.pair_weights[grazing.wi[:, 2] < 0.5]) > 0.5


def test_compute_usage_environment_spreads_wider():
    ambient = compute_usage("ambient", **SMALL)
    three = compute_usage("three-lights", **SMALL)

    def theta_d_bins(u):
        return np.count_nonzero(u.usage.sum(axis=(0, 2)))

    assert theta_d_bins(ambient) > 2 * theta_d_bins(three)
    assert ambient.lights_grey and three.lights_grey


def test_compute_usage_xml_object_choice(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text(SCENE_XML)
    with pytest.raises(InvalidParameterError, match="object_id"):
        compute_usage(path)
    with pytest.raises(InvalidParameterError, match="no shape with id 'lamp'"):
        compute_usage(path, object_id="lamp")
    ball = compute_usage(path, object_id="ball")
    wall = compute_usage(path, object_id="wall")
    assert ball.metadata["resolution"] == [16, 16]
    assert ball.usage.sum() == pytest.approx(1.0) and wall.usage.sum() == pytest.approx(1.0)
    # a flat wall seen head-on from the camera: theta_h spread is much smaller than the sphere's
    assert np.count_nonzero(wall.marginal()) < np.count_nonzero(ball.marginal())


def test_compute_usage_bad_scene(tmp_path):
    with pytest.raises(UnknownNameError, match="three-lights"):
        compute_usage("no-such-scene")
    with pytest.raises(DataFormatError, match="no such scene file"):
        compute_usage(tmp_path / "missing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<scene version='3.0.0'><shape type='nonsense'/></scene>")
    with pytest.raises(DataFormatError, match="cannot load"):
        compute_usage(bad)


def test_usage_file_round_trip_and_errors(grazing, tmp_path):
    path = tmp_path / "u.npz"
    write_usage(grazing, path)
    back = read_usage(path)
    np.testing.assert_array_equal(back.usage, grazing.usage)
    np.testing.assert_array_equal(back.error_weights, grazing.error_weights)
    np.testing.assert_array_equal(back.wi, grazing.wi)
    assert back.scene == "grazing"
    with pytest.raises(Exception, match="already exists"):
        write_usage(grazing, path)
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DataFormatError, match="t.npz"):
        read_usage(truncated)
    wrong = tmp_path / "w.npz"
    np.savez(wrong, usage=grazing.usage * 2, light_rgb=grazing.light_rgb)
    with pytest.raises(DataFormatError, match="sums to"):
        read_usage(wrong)


def test_cli_usage_writes_table_and_plot(tmp_path, capsys):
    out, plot = tmp_path / "u.npz", tmp_path / "u.png"
    argv = ["usage", "--scene", "three-lights", "--out", str(out), "--plot", str(plot),
            "--resolution", "16x16", "--rays-per-pixel", "1"]  # fmt: skip
    assert main(argv) == 0
    assert read_usage(out).scene == "three-lights"
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "direction pairs" in capsys.readouterr().out
    assert main(argv) == 2  # exists, no --force
    assert "already exists" in capsys.readouterr().err


def test_cli_usage_bad_scene_leaves_no_file(tmp_path, capsys):
    out = tmp_path / "u.npz"
    assert main(["usage", "--scene", "nope", "--out", str(out)]) == 2
    assert "unknown scene" in capsys.readouterr().err
    assert not out.exists()
    assert main(["usage", "--scene", "grazing", "--out", str(tmp_path / "u.txt")]) == 2
