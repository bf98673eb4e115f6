"""A DataLoader with 2 workers streaming route-1 patches made on demand
(flawforge.torch.SampleDataset) vs reading the same patches from disk (the
ImageFolder that `generate` wrote, decoded by PIL as torchvision's loader
does), in one run. Both yield float tensors (3, S, S) in [0, 1]; prints
patches/s (medians over epochs) and checks that the two sets of patches are
the same pixels.

    PYTHONPATH=build/python python3 bench/python_dataloader.py [recipe] [samples=48] [epochs=3]
"""

import glob
import os
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np
import torch
from PIL import Image

import flawforge
from flawforge.torch import SampleDataset, collate_patches


class PngFolder(torch.utils.data.Dataset):
    """What a user reads with: every PNG under a folder, PIL, to a tensor."""

    def __init__(self, root):
        self.files = sorted(glob.glob(os.path.join(root, "**", "*.png"), recursive=True))

    def __len__(self):
        return len(self.files)

    def __getitem__(self, k):
        with Image.open(self.files[k]) as im:
            a = np.array(im.convert("RGB"))
        return torch.from_numpy(a).permute(2, 0, 1).float().div_(255.0)


def epoch_rate(loader, count):
    t0 = time.perf_counter()
    n = 0
    for batch in loader:
        n += count(batch)
    return n / (time.perf_counter() - t0), n


def main():
    recipe_path = sys.argv[1] if len(sys.argv) > 1 else "examples/corrosion_pipe.yaml"
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 48
    epochs = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    torch.set_num_threads(1)
    recipe = flawforge.Recipe(recipe_path, count=samples)
    tmp = tempfile.mkdtemp()
    try:
        out = os.path.join(tmp, "ds")
        t0 = time.perf_counter()
        recipe.generate(out, threads=2)
        gen_s = time.perf_counter() - t0
        folder = os.path.join(out, "imagefolder")
        disk = PngFolder(folder)
        stream = SampleDataset(recipe, split=None, patches=True)
        kw = dict(num_workers=2, persistent_workers=False)
        stream_loader = torch.utils.data.DataLoader(stream, batch_size=4, collate_fn=collate_patches, **kw)
        disk_loader = torch.utils.data.DataLoader(disk, batch_size=64, **kw)
        rs, rd = [], []
        for _ in range(epochs):
            r, n_stream = epoch_rate(stream_loader, lambda b: b["image"].shape[0])
            rs.append(r)
            r, n_disk = epoch_rate(disk_loader, lambda b: b.shape[0])
            rd.append(r)
        # The same pixels: every patch on disk is one of the streamed patches.
        streamed = {}
        for i in range(samples):
            item = stream[i]
            for k in range(item["image"].shape[0]):
                streamed[item["image"][k].numpy().tobytes()] = True
        same = all(disk[k].numpy().tobytes() in streamed for k in range(len(disk)))
        print(f"recipe {recipe_path}: {samples} samples, generate on 2 threads {gen_s:.1f} s")
        print(f"streamed (SampleDataset, 2 workers): {n_stream} patches/epoch, "
              f"median {statistics.median(rs):.0f} patches/s")
        print(f"from disk (PNG ImageFolder + PIL, 2 workers): {n_disk} patches/epoch, "
              f"median {statistics.median(rd):.0f} patches/s")
        print(f"ratio streamed/disk {statistics.median(rs) / statistics.median(rd):.2f}; "
              f"disk patches found among the streamed ones: {same}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
