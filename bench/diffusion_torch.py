#!/usr/bin/python3
"""The PyTorch peer of bench/diffusion_bench.cc: the same UNet (route 3's cpu
preset: 32 channels, levels x1 x2 x4, GroupNorm(8), SiLU, one ResBlock per
level, two at the bottom, x0 prediction), the same training step (mask-weighted
x0 loss, AdamW, the weights' moving average) and the same 25-step DDIM sampler,
written as a PyTorch user would. Prints medians over repetitions.

  diffusion_torch.py [threads=2] [reps=5] [steps=5] [batch=8] [size=128]
"""
import copy
import math
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class ResBlock(nn.Module):
    def __init__(self, cin, cout, emb):
        super().__init__()
        self.norm1 = nn.GroupNorm(8, cin)
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1)
        self.emb_proj = nn.Linear(emb, cout)
        self.norm2 = nn.GroupNorm(8, cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.skip = nn.Conv2d(cin, cout, 1) if cin != cout else None

    def forward(self, x, e):
        h = self.conv1(F.silu(self.norm1(x)))
        h = h + self.emb_proj(e)[:, :, None, None]
        h = self.conv2(F.silu(self.norm2(h)))
        return h + (self.skip(x) if self.skip is not None else x)


class UNet(nn.Module):
    def __init__(self, channels=1, base=32, mults=(1, 2, 4), num_types=5):
        super().__init__()
        emb = 4 * base
        self.base = base
        self.time_mlp = nn.Sequential(nn.Linear(base, emb), nn.SiLU(), nn.Linear(emb, emb))
        self.type_embedding = nn.Embedding(num_types + 1, emb)
        self.conv_in = nn.Conv2d(channels + 1, base, 3, padding=1)
        self.down, self.downsample = nn.ModuleList(), nn.ModuleList()
        ch, skips = base, []
        for i, m in enumerate(mults):
            self.down.append(ResBlock(ch, base * m, emb))
            ch = base * m
            skips.append(ch)
            if i + 1 < len(mults):
                self.downsample.append(nn.Conv2d(ch, ch, 3, stride=2, padding=1))
        self.mid1, self.mid2 = ResBlock(ch, ch, emb), ResBlock(ch, ch, emb)
        self.up, self.upsample = nn.ModuleList(), nn.ModuleList()
        for i in reversed(range(len(mults))):
            self.up.append(ResBlock(ch + skips[i], base * mults[i], emb))
            ch = base * mults[i]
            if i > 0:
                self.upsample.append(nn.Conv2d(ch, ch, 3, padding=1))
        self.norm_out = nn.GroupNorm(8, ch)
        self.conv_out = nn.Conv2d(ch, channels, 3, padding=1)

    def forward(self, x, mask, t, typ):
        half = self.base // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / half)
        a = (t * 1000.0)[:, None] * freqs[None]
        e = self.time_mlp(torch.cat([a.sin(), a.cos()], 1)) + self.type_embedding(typ)
        h = self.conv_in(torch.cat([x, mask], 1))
        hs = []
        for i, block in enumerate(self.down):
            h = block(h, e)
            hs.append(h)
            if i < len(self.downsample):
                h = self.downsample[i](h)
        h = self.mid2(self.mid1(h, e), e)
        for j, block in enumerate(self.up):
            h = block(torch.cat([h, hs.pop()], 1), e)
            if j < len(self.upsample):
                h = self.upsample[j](F.interpolate(h, scale_factor=2, mode="nearest"))
        return self.conv_out(F.silu(self.norm_out(h)))


def alpha_bar(t, s=0.008):
    f = math.cos((t + s) / (1 + s) * math.pi / 2)
    f0 = math.cos(s / (1 + s) * math.pi / 2)
    return min(max(f * f / (f0 * f0), 1e-5), 1 - 1e-6)


@torch.inference_mode()
def sample(net, known, mask, typ, steps=25):
    keep = 1 - mask
    n = known.shape[0]
    types = torch.full((n,), typ, dtype=torch.long)
    x = mask * torch.randn_like(known) + keep * known
    for k in range(steps, 0, -1):
        t = k / steps
        ab, ab_prev = alpha_bar(t), (1.0 if k == 1 else alpha_bar((k - 1) / steps))
        x0 = net(x, mask, torch.full((n,), t), types).clamp(-1, 1)
        if k == 1:
            break
        eps = (x - math.sqrt(ab) * x0) / math.sqrt(1 - ab)
        x = mask * (math.sqrt(ab_prev) * x0 + math.sqrt(1 - ab_prev) * eps) + keep * known
    return x0


def main():
    threads, reps, steps, batch, size = (int(a) for a in (sys.argv[1:] + ["2", "5", "5", "8", "128"][len(sys.argv) - 1:]))
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    net = UNet()
    ema = copy.deepcopy(net)
    opt = torch.optim.AdamW(net.parameters(), lr=5e-4, weight_decay=0.0)
    x0 = torch.rand(batch, 1, size, size) * 2 - 1
    mask = (torch.rand(batch, 1, size, size) > 0.7).float()
    t = torch.rand(batch)
    typ = torch.randint(0, 6, (batch,))
    eps = torch.randn(batch, 1, size, size)
    ab = torch.rand(batch, 1, 1, 1)

    phase = [[], [], [], []]

    def step():
        t0 = time.perf_counter()
        x_t = mask * (ab.sqrt() * x0 + (1 - ab).sqrt() * eps) + (1 - mask) * x0
        pred = net(x_t, mask, t, typ)
        w = mask + 0.05 * (1 - mask)
        loss = (w * (pred - x0) ** 2).sum() / w.sum()
        t1 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        with torch.no_grad():
            for pe, p in zip(ema.parameters(), net.parameters()):
                pe.mul_(0.999).add_(p, alpha=0.001)
        t4 = time.perf_counter()
        for k, (a, b) in enumerate(zip((t0, t1, t2, t3), (t1, t2, t3, t4))):
            phase[k].append(b - a)
        return loss.item()

    net.train()
    step()
    for p in phase:
        p.clear()
    rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        rates.append(steps / (time.perf_counter() - t0))
    print(f"train {size}px batch {batch} threads {threads}: {statistics.median(rates):.3f} steps/s")
    ms = [1e3 * statistics.median(p) for p in phase]
    print(f"  phases ms: forward {ms[0]:.1f}, backward {ms[1]:.1f}, adamw {ms[2]:.1f}, average {ms[3]:.1f}")
    ema.eval()
    known = torch.rand(1, 1, size, size) * 2 - 1
    mk = torch.zeros(1, 1, size, size)
    mk[:, :, size // 4:3 * size // 4, size // 4:3 * size // 4] = 1
    rates = []
    for r in range(reps + 1):
        t0 = time.perf_counter()
        sample(ema, known, mk, 1)
        if r > 0:
            rates.append(1 / (time.perf_counter() - t0))
    print(f"sample {size}px 25 DDIM steps threads {threads}: {statistics.median(rates):.3f} images/s")


if __name__ == "__main__":
    main()
