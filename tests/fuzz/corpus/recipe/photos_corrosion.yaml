# Route 1 on photos of good parts: corrosion pits and thinning added to the
# CC0 photo of a brushed metal sheet in examples/photos/ (any folder or glob of
# 8/16-bit grey or RGB images works the same way).
version: 1
seed: 5
count: 50

input:
  images: photos/*.png              # relative to this recipe's folder
  color_space: srgb
  pixel_size_um: 30

generator: surface
surface:
  lights:
    - {azimuth_deg: 120, elevation_deg: 25, intensity: 1.0}
  ambient: 0.1
  diffuse: 0.8
  specular: 0.2
  shininess: 25
  defects:
    - type: corrosion
      count: {choice: [1, 2]}
      max_depth_um: {uniform: [100, 400]}
      radius_mm: {uniform: [1.0, 3.0]}
      tint: {}
    - type: crack
      count: {choice: [0, 1]}
      depth_um: {uniform: [30, 80]}
      length_mm: {uniform: [2, 6]}

patches: {size: 200, stride: 156, ng_min_pixels: 30, ng_min_depth_um: 20}
writers: {imagefolder: {}, mvtec: {}, coco: {}}
