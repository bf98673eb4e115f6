# The default recipe (scripts/demo): local wall thinning by corrosion on the
# inside of a steel pipe (paper §2, Fig. 1), grown by a cellular automaton on
# the built-in brushed-steel surface and shaded under a raking light with cast
# shadows, plus a few pits and scratches. Replace `builtin` with
# `images: photos/*.png` (and set pixel_size_um) to use photos of good parts.
version: 1
seed: 2024
count: 300

input:
  builtin: {finish: brushed, width: 512, height: 512, color: true, tint_bgr: [1.0, 0.98, 0.95]}
  pixel_size_um: 40                 # 512 px = 20.5 mm of pipe wall

generator: surface
surface:
  lights:
    - {azimuth_deg: 30, elevation_deg: 20, intensity: 1.0}   # a raking lamp beside the camera
  ambient: 0.08
  diffuse: 0.75
  specular: 0.25
  shininess: 30
  shadows: true
  shadow_softness_um: 3
  defects:
    - type: corrosion               # wall thinning, elongated along the pipe axis (x)
      count: {choice: {values: [0, 1, 2, 3], weights: [2, 4, 3, 1]}}
      max_depth_um: {uniform: [80, 600]}
      radius_mm: {uniform: [1.5, 4.0]}
      nuclei: {uniform: [2, 7]}
      steps: 60
      dissolution_probability: 0.15
      anisotropy: 1.6
      anisotropy_angle_deg: 0
      roughness: 0.35
      tint: {color_bgr: [0.05, 0.13, 0.30], strength: 0.7, noise_scale_mm: 0.4, noise_amount: 0.6}
    - type: pit
      count: {choice: [0, 0, 1, 2]}
      profile: {choice: [hemisphere, cone, gaussian]}
      depth_um: {uniform: [30, 150]}
      radius_mm: {uniform: [0.1, 0.35]}
    - type: scratch
      count: {choice: [0, 0, 0, 1]}
      profile: {choice: [V, U]}
      width_mm: {uniform: [0.08, 0.25]}
      length_mm: {uniform: [3, 10]}
      depth_um: {uniform: [10, 40]}
      angle_deg: {uniform: [0, 180]}
      curvature: {uniform: [-0.2, 0.2]}

patches:
  size: 200                         # the paper's 200x200 patches
  stride: 156                       # 3x3 patches cover a 512x512 sample
  ng_min_pixels: 30                 # NG: >= 30 pixels deeper than 20 µm
  ng_min_depth_um: 20
  keep_ok: 0.5                      # OK patches outnumber NG ones; keep half
  depth_bins_um: [50, 100, 200, 300, 400]

split: {val_fraction: 0.2, test_fraction: 0.0}

writers:
  imagefolder: {unit: patch}
  mvtec: {unit: patch}
  coco: {}
