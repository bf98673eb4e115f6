"""flawforge.render: one linear image per light and the ground truth, then
photometric stereo on them through flawforge.ps."""

import numpy as np
import pytest

import flawforge


def test_render_returns_images_and_layers(scene_text):
    s = flawforge.render(scene_text)
    assert len(s["images"]) == 6 and len(s["lights"]) == 6
    for image in s["images"]:
        assert image.shape == (64, 64, 3) and image.dtype == np.float32
    assert s["light_directions"].shape == (6, 3)
    assert np.allclose(np.linalg.norm(s["light_directions"], axis=1), 1.0, atol=1e-6)
    mask = s["mask"] > 0
    assert mask.all()  # the plate fills the view
    assert s["normal"].shape == (64, 64, 3)
    assert len(s["defects"]) == 1 and s["defects"][0]["type"] == "dent"
    dent = s["defect_mask"] > 0
    assert dent.any() and not dent.all()
    assert s["defect_depth_um"][dent].max() > 50
    assert (s["defect_id"][dent] == 1).all()
    # Deterministic.
    again = flawforge.render(scene_text)
    assert np.array_equal(again["images"][3], s["images"][3])


def test_photometric_stereo_on_a_render_finds_the_dent(scene_text):
    s = flawforge.render(scene_text)
    r = flawforge.ps.solve(s["images"], s["light_directions"], solver="lambertian",
                           intensities=s["light_intensities"], mask=s["mask"])
    dot = np.clip(np.sum(r["normal"] * s["normal"], axis=-1), -1, 1)
    err = np.degrees(np.arccos(dot))
    # A matte plate under six lights: the solved normals are the rendered ones.
    assert np.median(err) < 1.0
    height = flawforge.ps.integrate(r["normal"], pixel_size_um=16000 / 64)
    dent = s["defect_mask"] > 0
    # The dent is lower than the plate around it.
    assert height[dent].mean() < height[~dent].mean()


def test_a_bad_scene_is_a_flawforge_error(scene_text, tmp_path):
    with pytest.raises(flawforge.Error) as e:
        flawforge.render(scene_text.replace("type: plate", "type: plaet"))
    assert "plaet" in e.value.what
    with pytest.raises(flawforge.Error):
        flawforge.render(tmp_path / "missing.yaml")
