"""flawforge.torch.SampleDataset: samples made on demand for a DataLoader."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import flawforge  # noqa: E402
from flawforge.torch import SampleDataset, collate_patches  # noqa: E402


def test_whole_samples(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text, count=12)
    ds = SampleDataset(r, split="train", patches=False)
    assert len(ds) == len(r.indices("train"))
    item = ds[0]
    assert item["image"].shape == (3, 96, 128) and item["image"].dtype == torch.float32
    assert 0.0 <= item["image"].min() and item["image"].max() <= 1.0
    s = r.sample(item["index"])
    # The tensor is the written image, RGB, scaled to [0, 1].
    assert torch.equal(item["image"], torch.from_numpy(s["image"]).permute(2, 0, 1).float() / 255)
    assert item["label"] == (1 if s["label"] == "NG" else 0)


def test_patches_follow_the_recipe_grid_and_labels(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text, count=12)
    ds = SampleDataset(r, split=None, patches=True)
    item = ds[5]
    s = r.sample(5)
    patches = s["record"]["patches"]
    assert item["image"].shape[0] == len(patches) > 0
    assert item["image"].shape[1:] == (3, 32, 32)
    for k, p in enumerate(patches):
        x, y, w, h = p["rect"]
        crop = torch.from_numpy(np.ascontiguousarray(s["image"][y:y + h, x:x + w]))
        assert torch.equal(item["image"][k], crop.permute(2, 0, 1).float() / 255)
        assert item["label"][k] == (1 if p["label"] == "NG" else 0)


def test_dataloader_workers_give_the_same_batches(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text, count=10)
    ds = SampleDataset(r, split=None, patches=True)
    serial = list(torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate_patches))
    workers = list(torch.utils.data.DataLoader(ds, batch_size=3, num_workers=2,
                                               collate_fn=collate_patches))
    assert len(serial) == len(workers) == 4
    for a, b in zip(serial, workers):
        for key in ("image", "label", "depth_bin", "index"):
            assert torch.equal(a[key], b[key])
    labels = torch.cat([b["label"] for b in serial])
    assert (labels == 1).any() and (labels == 0).any()


def test_transform_and_bad_split(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    ds = SampleDataset(r, split=None, patches=False, transform=lambda t: t[:1])
    assert ds[0]["image"].shape == (1, 96, 128)
    with pytest.raises(ValueError):
        SampleDataset(r, split="holdout")
    with pytest.raises(IndexError):
        ds[len(ds)]
