"""Captures under known point lights and the per-texel samples of their photographs."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import DataFormatError, get_model
from scenes.images import read_exr, write_exr
from scenes.svbrdf import CaptureSettings, capture, light_positions, material_maps
from scenes.svbrdf.light_stage import CAMERA_DISTANCE, LIGHT_DISTANCE, held_out_positions
from scenes.svbrdf.texel_samples import CODES, EDGE_CODE, read_views, texel_samples


@pytest.fixture(scope="module")
def mosaic(tmp_path_factory):
    out = tmp_path_factory.mktemp("capture")
    settings = CaptureSettings(lights=4, resolution=16, spp=4, held_out=1)
    return capture("tile-mosaic", settings, out), out


def test_capture_writes_the_pairs_the_truth_and_its_record(mosaic):
    result, out = mosaic
    assert [p[0].name for p in result.pairs] == [f"light_0{k}.exr" for k in range(4)]
    assert [p[1].name for p in result.held_out] == ["held_out_00.xml"]
    record = json.loads((out / "capture.json").read_text())
    assert record["material"] == "tile-mosaic" and record["model"] == "gltf"
    assert len(record["lights"]) == 4 and record["texture_size"] == 16
    truth = read_exr(out / "truth" / "base_color.exr")
    expected = material_maps("tile-mosaic", 16).params["base_color"]
    np.testing.assert_allclose(truth, expected, atol=1e-6)  # UV space, row 0 at v = 0
    xml = result.pairs[0][1].read_text()
    assert 'type="rectangle"' in xml and "placeholder" in xml and xml.count("<emitter") == 1


def test_samples_of_the_capture_are_the_truth_model(mosaic):
    result, _ = mosaic
    views = read_views(result.pairs, 16)
    assert all(v.counts["used"] == 16 * 16 for v in views)  # pixels = texels, every one used
    samples = texel_samples(views, 16)
    maps = material_maps("tile-mosaic", 16).texel_params()
    model = get_model("gltf")
    with jax.enable_x64(True):
        params = {k: jnp.asarray(v[samples.texel]) for k, v in maps.items()}
        params = {k: v if v.shape[-1] == 3 else v[:, 0] for k, v in params.items()}
        f = jax.vmap(model.eval)(params, jnp.asarray(samples.wi), jnp.asarray(samples.wo))
    predicted = np.asarray(f) * samples.wi[:, 2:3]
    relative = np.abs(predicted - samples.y) / np.maximum(samples.y, 1e-2)
    assert np.median(relative) < 5e-3 and np.percentile(relative, 95) < 3e-2  # pixel areas, 4 spp


def test_layouts_put_highlights_on_the_sample():
    dome = light_positions("dome", 16)
    np.testing.assert_allclose(np.linalg.norm(dome, axis=1), LIGHT_DISTANCE)
    # a light at polar angle theta has its highlight at radius d tan(theta / 2)
    polar = np.arccos(dome[:, 2] / LIGHT_DISTANCE)
    assert np.sum(CAMERA_DISTANCE * np.tan(polar / 2) <= 1.25 + 1e-9) == 12
    flash = light_positions("flash", 8)
    assert np.all(np.hypot(flash[:, 0], flash[:, 1]) <= 0.6) and np.all(
        flash[:, 2] == CAMERA_DISTANCE
    )
    assert not np.any(
        np.all(np.isclose(held_out_positions("dome", 4)[:, None], dome[None]), axis=2)
    )


def test_pixels_across_texel_edges_are_dropped(mosaic):
    result, _ = mosaic
    views = read_views(result.pairs[:1], 6)  # 16 pixels over 6 texels: some straddle edges
    counts = views[0].counts
    assert counts["texel edge"] > 0 and counts["used"] + counts["texel edge"] == 256
    assert CODES[EDGE_CODE] == "texel edge"
    kept = read_views(result.pairs[:1], 6, keep_edges=True)[0].counts
    assert kept["used"] == 256


def test_bad_input_is_one_line(mosaic, tmp_path):
    result, _ = mosaic
    (image, scene), (other, _) = result.pairs[0], result.pairs[1]
    small = tmp_path / "small.exr"
    write_exr(small, read_exr(other)[:8, :8])
    with pytest.raises(DataFormatError, match="differ in size"):
        read_views([(image, scene), (small, scene)], 16)
    broken = tmp_path / "nan.exr"
    pixels = read_exr(image).copy()
    pixels[3, 4, 1] = math.nan
    write_exr(broken, pixels)
    with pytest.raises(DataFormatError, match="NaN"):
        read_views([(broken, scene)], 16)
    mesh = tmp_path / "quad.obj"
    mesh.write_text(
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 1//1 3//1 4//1\n"
    )
    no_uv = tmp_path / "no_uv.xml"
    text = scene.read_text().replace(
        '<shape type="rectangle" id="sample">',
        f'<shape type="obj" id="sample"><string name="filename" value="{mesh}"/>',
    )
    no_uv.write_text(text)
    with pytest.raises(DataFormatError, match="no texture coordinates"):
        read_views([(image, no_uv)], 16)
