# Route 1 (paper §2): defects grown as depth fields on the built-in brushed
# steel surface and shaded under one raking light. Swap `builtin` for
# `images: photos/*.png` to use photos of good parts instead.
version: 1
seed: 2024
count: 100
input:
  builtin: {finish: brushed, width: 512, height: 512, color: true, tint_bgr: [1.0, 0.98, 0.95]}
  pixel_size_um: 40
generator: surface
surface:
  lights:
    - {azimuth_deg: 30, elevation_deg: 20, intensity: 1.0}
  ambient: 0.08
  diffuse: 0.75
  specular: 0.25
  shininess: 30
  shadows: true
  shadow_softness_um: 3
  defects:
    - type: corrosion
      count: {choice: {values: [0, 1, 2], weights: [1, 3, 2]}}
      max_depth_um: {uniform: [150, 500]}
      radius_mm: {uniform: [1.5, 4.0]}
      nuclei: {uniform: [2, 7]}
      steps: 60
      dissolution_probability: 0.15
      anisotropy: 1.6
      anisotropy_angle_deg: 0
      roughness: 0.35
      tint: {color_bgr: [0.05, 0.13, 0.30], strength: 0.7, noise_scale_mm: 0.4, noise_amount: 0.6}
    - type: pit
      count: {choice: [0, 1, 2, 3]}
      profile: {choice: [hemisphere, cone, gaussian]}
      depth_um: {uniform: [30, 120]}
      radius_mm: {uniform: [0.1, 0.35]}
    - type: scratch
      count: {choice: [0, 0, 1]}
      profile: {choice: [V, U]}
      width_mm: {uniform: [0.08, 0.25]}
      length_mm: {uniform: [3, 10]}
      depth_um: {uniform: [10, 40]}
      angle_deg: {uniform: [0, 180]}
      curvature: {uniform: [-0.2, 0.2]}
    - type: crack
      count: {choice: [0, 0, 0, 1]}
      depth_um: {uniform: [30, 100]}
      length_mm: {uniform: [2, 8]}
      width_mm: {uniform: [0.05, 0.11]}
      branch_probability: 0.04
      max_branches: 4
