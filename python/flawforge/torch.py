"""A PyTorch dataset that generates flawforge samples on demand.

    from flawforge.torch import SampleDataset, collate_patches
    ds = SampleDataset("recipe.yaml", split="train", patches=True)
    loader = torch.utils.data.DataLoader(ds, batch_size=8, num_workers=2,
                                         collate_fn=collate_patches)

Sample i is a pure function of (recipe, seed, i): an item is the same in every
DataLoader worker, every epoch and every run, and the same pixels `flawforge
generate` writes (so training may stream synthetic data instead of reading
it from disk). A `transform` with randomness of its own draws from torch's
per-worker generator, as usual.

With patches=False an item is one whole sample:
    {"image": float tensor (C, H, W) in [0, 1], "mask": uint8 tensor (H, W),
     "label": 0 (OK) or 1 (NG), "index": sample index}
With patches=True (the recipe's `patches:` grid and OK/NG rule) an item is
every labelled patch of one sample:
    {"image": (P, C, S, S), "label": (P,), "depth_bin": (P,),
     "max_depth_um": (P,), "index": (P,)}
and collate_patches concatenates the patches of a batch of samples.
"""

import numpy as np
import torch

from ._core import Recipe

__all__ = ["SampleDataset", "collate_patches"]


def _to_tensor(image):
    """(H, W[, C]) uint8/uint16/float array -> float tensor (C, H, W)."""
    a = np.asarray(image)
    if a.dtype == np.uint8:
        t = torch.from_numpy(a).float().div_(255.0)
    elif a.dtype == np.uint16:
        t = torch.from_numpy(a.astype(np.float32)).div_(65535.0)
    else:
        t = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))
    if t.ndim == 2:
        t = t.unsqueeze(0)
    else:
        t = t.permute(2, 0, 1).contiguous()
    return t


class SampleDataset(torch.utils.data.Dataset):
    """Map-style dataset over the samples of one split of a recipe."""

    def __init__(self, recipe, split="train", patches=True, transform=None):
        self.recipe = recipe if isinstance(recipe, Recipe) else Recipe(recipe)
        if split not in ("train", "val", "test", None):
            raise ValueError(f"split must be 'train', 'val', 'test' or None, not {split!r}")
        self.split = split
        self.patches = patches
        self.transform = transform
        self.indices = self.recipe.indices(split)

    def __len__(self):
        return len(self.indices)

    def _image(self, array):
        t = _to_tensor(array)
        return self.transform(t) if self.transform is not None else t

    def __getitem__(self, k):
        if k < 0:
            k += len(self.indices)
        if not 0 <= k < len(self.indices):
            raise IndexError(f"item {k} is outside 0..{len(self.indices) - 1}")
        index = self.indices[k]
        s = self.recipe.sample(index)
        if not self.patches:
            return {
                "image": self._image(s["image"]),
                "mask": torch.from_numpy(np.ascontiguousarray(s["mask"])),
                "label": 1 if s["label"] == "NG" else 0,
                "index": index,
            }
        image = s["image"]
        crops, labels, bins, depths = [], [], [], []
        for p in s["record"]["patches"]:
            x, y, w, h = p["rect"]
            crops.append(self._image(image[y:y + h, x:x + w]))
            labels.append(1 if p["label"] == "NG" else 0)
            bins.append(p["depth_bin"])
            depth = p["max_depth_um"]
            depths.append(float("nan") if depth is None else depth)
        if crops:
            stacked = torch.stack(crops)
        else:
            channels = 1 if image.ndim == 2 else image.shape[2]
            stacked = torch.zeros((0, channels, 0, 0))
        n = len(crops)
        return {
            "image": stacked,
            "label": torch.tensor(labels, dtype=torch.long),
            "depth_bin": torch.tensor(bins, dtype=torch.long),
            "max_depth_um": torch.tensor(depths, dtype=torch.float32),
            "index": torch.full((n,), index, dtype=torch.long),
        }


def collate_patches(items):
    """Concatenates the patches of several samples into one batch."""
    items = [it for it in items if it["image"].shape[0] > 0]
    if not items:
        return {"image": torch.zeros((0, 1, 0, 0)), "label": torch.zeros(0, dtype=torch.long),
                "depth_bin": torch.zeros(0, dtype=torch.long),
                "max_depth_um": torch.zeros(0), "index": torch.zeros(0, dtype=torch.long)}
    return {key: torch.cat([it[key] for it in items]) for key in items[0]}
