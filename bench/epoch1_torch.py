#!/usr/bin/python3
"""PyTorch peer of flawforge's first training epoch (docs/judge.md, "The first
epoch"): torchvision's MobileNetV2 (2 classes) trained as `flawforge train`
does (AdamW lr 1e-3, weight decay 1e-4, linear warm-up over the first epoch,
OK and NG drawn equally often, flips and quarter turns, ImageNet
normalisation, batch 32, last partial batch dropped) on an ImageFolder
(OK/, NG/) with 20% of each class held out. After each epoch it prints the
validation AUROC three ways: eval mode (BatchNorm running statistics, as
always used for scoring), batch statistics (train-mode BatchNorm on the
validation batches), and after "precise BN" (running statistics recomputed
as the plain average over K training batches with the epoch's final weights).

    epoch1_torch.py DATASET [size=200] [width=1.0] [epochs=1] [threads=2] [seed=0]
"""
import os
import sys
import time

import numpy as np
import torch
import torchvision
from PIL import Image

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def load(folder, size):
    imgs, labels = [], []
    for label, cls in ((0, "OK"), (1, "NG")):
        d = os.path.join(folder, cls)
        for name in sorted(os.listdir(d)):
            im = Image.open(os.path.join(d, name)).convert("RGB")
            if im.size != (size, size):
                im = im.resize((size, size), Image.BOX)
            imgs.append(torch.from_numpy(np.asarray(im).copy()).permute(2, 0, 1))
            labels.append(label)
    return torch.stack(imgs), torch.tensor(labels)


def auroc(scores, labels):
    # Mann-Whitney U with mid-ranks for ties.
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels)
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and sorted_s[j + 1] == sorted_s[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1
        i = j + 1
    pos = y == 1
    n1, n0 = pos.sum(), (~pos).sum()
    return (ranks[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)


def normalise(u8):
    return (u8.float() / 255.0 - MEAN) / STD


def augment(x, g):
    out = []
    for im in x:
        if torch.rand(1, generator=g).item() < 0.5:
            im = im.flip(2)
        if torch.rand(1, generator=g).item() < 0.5:
            im = im.flip(1)
        im = torch.rot90(im, int(torch.randint(0, 4, (1,), generator=g)), (1, 2))
        out.append(im)
    return torch.stack(out)


def scores_of(net, x, train_bn):
    net.train(train_bn)
    out = []
    with torch.no_grad():
        for b in range(0, len(x), 32):
            f = net.features(normalise(x[b:b + 32]))
            f = torch.nn.functional.adaptive_avg_pool2d(f, 1).flatten(1)
            out.append(torch.softmax(net.classifier[1](f), 1)[:, 1])
    return torch.cat(out).numpy()


def main():
    folder = sys.argv[1]
    size = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    width = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
    epochs = int(sys.argv[4]) if len(sys.argv) > 4 else 1
    threads = int(sys.argv[5]) if len(sys.argv) > 5 else 2
    seed = int(sys.argv[6]) if len(sys.argv) > 6 else 0
    torch.set_num_threads(threads)
    x, y = load(folder, size)
    g = torch.Generator().manual_seed(seed)
    val = torch.zeros(len(y), dtype=torch.bool)
    for c in (0, 1):
        idx = (y == c).nonzero().flatten()
        idx = idx[torch.randperm(len(idx), generator=g)]
        val[idx[: int(round(0.2 * len(idx)))]] = True
    xt, yt, xv, yv = x[~val], y[~val], x[val], y[val]
    print("train %d (%d NG), validate %d (%d NG), %d px, width %g, %d thread(s)"
          % (len(yt), int(yt.sum()), len(yv), int(yv.sum()), size, width, threads))
    torch.manual_seed(seed)
    net = torchvision.models.mobilenet_v2(num_classes=2, width_mult=width)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    steps = len(yt) // 32
    total = steps * max(epochs, 2)
    by_class = [(yt == c).nonzero().flatten() for c in (0, 1)]
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for epoch in range(1, epochs + 1):
        t0 = time.perf_counter()
        net.train()
        draws = []
        for _ in range(steps * 32):
            cls = by_class[int(torch.randint(0, 2, (1,), generator=g))]
            draws.append(int(cls[int(torch.randint(0, len(cls), (1,), generator=g))]))
        draws = torch.tensor(draws)
        batches = []
        loss_sum = 0.0
        for s in range(steps):
            step = (epoch - 1) * steps + s
            lr = 1e-3 * (step + 1) / steps if step < steps else \
                1e-3 * 0.5 * (1 + np.cos(np.pi * (step - steps) / max(1, total - steps)))
            for grp in opt.param_groups:
                grp["lr"] = lr
            idx = draws[s * 32:(s + 1) * 32]
            xb = normalise(augment(xt[idx], g))
            batches.append(xb)
            opt.zero_grad()
            loss = torch.nn.functional.cross_entropy(net(xb), yt[idx])
            loss.backward()
            opt.step()
            loss_sum += loss.item()
        state = {k: v.clone() for k, v in net.state_dict().items()}
        line = "epoch %d: train loss %.4f (%.0f s); val AUROC eval %.3f, batch stats %.3f" % (
            epoch, loss_sum / steps, time.perf_counter() - t0,
            auroc(scores_of(net, xv, False), yv), auroc(scores_of(net, xv, True), yv))
        net.load_state_dict(state)
        for k in (4, 8, 16):
            for bn in bns:
                bn.reset_running_stats()
                bn.momentum = None
            net.train()
            with torch.no_grad():
                for xb in batches[:k]:
                    net.features(xb)
            for bn in bns:
                bn.momentum = 0.1
            line += ", precise BN %d: %.3f" % (k, auroc(scores_of(net, xv, False), yv))
            net.load_state_dict(state)
        print(line, flush=True)


if __name__ == "__main__":
    main()
