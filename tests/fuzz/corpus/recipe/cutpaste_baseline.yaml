# CutPaste baseline (Li et al. 2021) on the built-in brushed surface.
version: 1
seed: 7
count: 200
input: {builtin: {finish: brushed, width: 256, height: 256}}
generator: cutpaste
cutpaste:
  anomaly_probability: 1.0
  variant: {choice: [patch, scar]}
  patch_area_ratio: {uniform: [0.02, 0.15]}
  patch_aspect_ratio: [0.3, 3.3]
  patch_color_jitter: 0.1
  scar_width_px: {uniform: [2, 16]}
  scar_length_px: {uniform: [10, 25]}
  scar_rotation_deg: {uniform: [-45, 45]}
  scar_color_jitter: 0.1

# The same dataset output as the physics-based route, so models can be compared.
patches: {size: 128, stride: 128, ng_min_pixels: 30}
split: {val_fraction: 0.2}
writers: {imagefolder: {}, mvtec: {}, coco: {}}
