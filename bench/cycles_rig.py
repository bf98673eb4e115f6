# Cycles' float images (light_NN.npy from bench/cycles_scene.py) -> a rig
# folder as a user's capture would be: 16-bit linear grey PNGs on one common
# scale (the brightest pixel of all images at TOP x 65535), rig.yaml with the
# scene's light directions and, unless --no-material, its material.
#
#   /usr/bin/python3 bench/cycles_rig.py CYCLES_DIR SCENE_DIR MASK.png OUT [--top 0.642]
#       [--intensity 1.0] [--no-material]
import argparse
import json
import os

import numpy as np
from PIL import Image

p = argparse.ArgumentParser()
p.add_argument("cycles")
p.add_argument("scene", help="folder written by cycles_export (scene.json)")
p.add_argument("mask")
p.add_argument("out")
p.add_argument("--top", type=float, default=0.642, help="brightest code / 65535")
p.add_argument("--intensity", type=float, default=1.0, help="every light's intensity in rig.yaml")
p.add_argument("--no-material", action="store_true")
a = p.parse_args()
os.makedirs(a.out, exist_ok=True)
sc = json.load(open(os.path.join(a.scene, "scene.json")))
lum = []
for k in range(len(sc["lights"])):
    rgb = np.load(os.path.join(a.cycles, f"light_{k:02d}.npy"))
    lum.append(0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2])
scale = a.top * 65535 / max(float(l.max()) for l in lum)
names = []
for k, l in enumerate(lum):
    name = f"light_{k:02d}.png"
    Image.fromarray(np.clip(np.round(l * scale), 0, 65535).astype(np.uint16), mode="I;16").save(
        os.path.join(a.out, name))
    names.append(name)
with open(os.path.join(a.out, "rig.yaml"), "w") as f:
    f.write("lights:\n")
    for l in sc["lights"]:
        d = l["direction_world"]  # the camera looks down -z with y up: camera = world axes
        f.write(f"  - {{direction: [{d[0]:.9f}, {d[1]:.9f}, {d[2]:.9f}], intensity: {a.intensity}}}\n")
    f.write("images: [" + ", ".join(names) + "]\n")
    f.write(f"mask: {os.path.relpath(os.path.abspath(a.mask), os.path.abspath(a.out))}\n")
    if not a.no_material:
        m = sc["material"]
        f.write(f"material: {{type: principled, base_color: {m['base_color'][:3]}, "
                f"metallic: {m['metallic']}, roughness: {m['roughness']}}}\n")
print(f"cycles_rig: {len(names)} images, {scale:.1f} codes per unit, brightest {a.top * 65535:.0f}")
