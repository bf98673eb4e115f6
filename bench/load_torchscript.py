#!/usr/bin/python3
"""Loads a model.pt written by `flawforge train` with torch.jit.load, runs
forward and features on a random batch of the model's input size, and
prints the shapes: proof that the export is real TorchScript.

    load_torchscript.py MODEL_DIR/model.pt
"""
import json
import os
import sys

import torch


def main():
    path = sys.argv[1]
    meta = json.load(open(os.path.join(os.path.dirname(path), "model.json")))
    size, channels = meta["input"]["size"], meta["input"]["channels"]
    m = torch.jit.load(path)
    x = torch.randn(2, channels, size, size)
    with torch.no_grad():
        logits = m(x)
        feats = m.features(x)
    print("torch.jit.load(%s): logits %s, features %s, P(NG) %s"
          % (path, tuple(logits.shape), tuple(feats.shape),
             torch.softmax(logits, 1)[:, 1].tolist()))


if __name__ == "__main__":
    main()
