# Route 1 on photos of good magnetic tiles (grey, ~100 µm per pixel, the tile
# filling the frame): the defect types such tiles show. Blowholes are dark
# occluded cavities, breaks bite the tile's corners and edges off (dark: the
# tile fills the image, so the removed part shows `background_level`), frays
# erode a stretch of an edge raggedly, stains are dark blotches and uneven
# finish a lighter or darker streaky band. About half the samples stay
# defect-free, so the good photos alone give a balanced OK/NG dataset.
#
# Put your photos of good tiles in photos/ beside this file (or edit `images`).
version: 1
seed: 14
count: 1200

input:
  images: photos/*.png              # relative to this recipe's folder
  color_space: srgb
  pixel_size_um: 100
  foreground: none                  # the tile fills the image: its outline is the image border

generator: surface
surface:
  # 0.46 defect-free + the ~8 % of the others whose counts all come out 0 ≈ half OK.
  defect_free_fraction: 0.46
  lights:
    - {azimuth_deg: 90, elevation_deg: 40, intensity: 1.0}
  ambient: 0.15
  diffuse: 0.75
  specular: 0.1
  shininess: 20
  defects:
    - type: blowhole
      count: {choice: {values: [0, 1, 2], weights: [1, 2, 1]}}
      radius_mm: {uniform: [0.2, 0.8]}
      elongation: {uniform: [1.0, 3.0]}
      depth_um: {uniform: [200, 700]}
    - type: break
      count: {choice: {values: [0, 1], weights: [3, 1]}}
      width_mm: {uniform: [1.0, 6.0]}
      depth_ratio: {uniform: [0.15, 0.5]}
      background_level: {uniform: [0.01, 0.05]}
    - type: fray
      count: {choice: {values: [0, 1], weights: [4, 1]}}
      length_mm: {uniform: [3, 12]}
      depth_mm: {uniform: [0.5, 2.0]}
      background_level: {uniform: [0.01, 0.05]}
    - type: stain
      count: {choice: {values: [0, 1], weights: [4, 1]}}
      size_mm: {uniform: [4, 15]}
      gain: {uniform: [0.55, 0.8]}
      edge_softness: {uniform: [0.05, 0.2]}
      roughness: 0.15
    - type: uneven
      count: {choice: {values: [0, 1], weights: [4, 1]}}
    - type: crack
      count: {choice: {values: [0, 1], weights: [4, 1]}}
      depth_um: {uniform: [60, 150]}
      length_mm: {uniform: [3, 10]}
      width_mm: {uniform: [0.1, 0.2]}

# Most patches of a defective tile are clean: keep a fifth of the OK patches.
patches: {size: 128, stride: 96, ng_min_pixels: 10, ng_min_depth_um: 20, keep_ok: 0.2}
writers: {imagefolder: {}}
