# DRAEM-style baseline (Zavrtanik et al. 2021) on the built-in brushed surface.
version: 1
seed: 7
count: 200
input: {builtin: {finish: brushed, width: 256, height: 256}}
generator: draem
draem:
  anomaly_probability: 0.5          # DRAEM trains on half normal, half anomalous
  scale_exponent: {choice: [0, 1, 2, 3, 4, 5]}
  rotation_deg: {uniform: [-90, 90]}
  threshold: 0.5
  beta: {uniform: [0, 0.8]}
  anomaly_source: procedural        # or input, or a folder / glob of textures (e.g. DTD)
  augment_ops: [brightness, gamma, invert, solarize, posterize, rotate90]
  num_augment_ops: 3
  min_component_area_px: 16

# The same dataset output as the physics-based route, so models can be compared.
patches: {size: 128, stride: 128, ng_min_pixels: 30}
split: {val_fraction: 0.2}
writers: {imagefolder: {}, mvtec: {}, coco: {}}
