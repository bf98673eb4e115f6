#!/usr/bin/python3
"""PyTorch peer of bench/train_bench.cc: torchvision's MobileNetV2 (2 classes)
on random batches, training (forward, backward, AdamW step) and inference
images/s, as the paper's setting (200x200, batch 32) and the fast preset
(128 px, width 0.5). Prints medians over repetitions, and the median
milliseconds of each phase of a training step. With "channels_last" it also
runs both with channels-last batches (a second peer line, flawforge's layout).

    train_torch.py [threads=2] [reps=5] [steps=3] [channels_last]
"""
import sys
import time

import torch
import torchvision


def run(name, width, size, batch, reps, steps, channels_last=False):
    torch.manual_seed(0)
    net = torchvision.models.mobilenet_v2(num_classes=2, width_mult=width)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    x = torch.randn(batch, 3, size, size)
    if channels_last:  # the batches only, as flawforge (the weights stay contiguous)
        x = x.contiguous(memory_format=torch.channels_last)
    y = torch.randint(0, 2, (batch,))

    # Seconds of each phase of one step: zero_grad, forward (with the loss), backward, AdamW step.
    phase = [[], [], [], []]

    def train_step():
        t0 = time.perf_counter()
        opt.zero_grad()
        t1 = time.perf_counter()
        loss = torch.nn.functional.cross_entropy(net(x), y)
        t2 = time.perf_counter()
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        for k, (a, b) in enumerate(((t0, t1), (t1, t2), (t2, t3), (t3, t4))):
            phase[k].append(b - a)

    net.train()
    train_step()
    for p in phase:
        p.clear()
    train_rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(steps):
            train_step()
        train_rates.append(steps * batch / (time.perf_counter() - t0))
    net.eval()
    infer_rates = []
    with torch.no_grad():
        net(x)
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(steps):
                net(x)
            infer_rates.append(steps * batch / (time.perf_counter() - t0))
    med = lambda v: sorted(v)[len(v) // 2]
    print("%-28s train %8.1f img/s   inference %8.1f img/s" % (name, med(train_rates), med(infer_rates)))
    print("%-28s step ms: zero_grad %.1f  forward %.1f  backward %.1f  optimizer %.1f"
          % (("",) + tuple(1e3 * med(p) for p in phase)))


def main():
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    torch.set_num_threads(threads)
    print("PyTorch %s (Python), %d thread(s), batch 32, median of %d x %d steps"
          % (torch.__version__, threads, reps, steps))
    run("mobilenet_v2 w1.0 200px", 1.0, 200, 32, reps, steps)
    run("fast preset w0.5 128px", 0.5, 128, 32, reps, steps)
    if len(sys.argv) > 4 and sys.argv[4] == "channels_last":
        run("w1.0 200px channels_last", 1.0, 200, 32, reps, steps, True)
        run("w0.5 128px channels_last", 0.5, 128, 32, reps, steps, True)


if __name__ == "__main__":
    main()
