# flawforge render examples/plate_textured_render.yaml -o out/plate_textured
#
# The dented metal plate of plate_dent_render.yaml with a PBR texture set
# (CC0 ambientCG Metal 055 A, tests/data/pbr/SOURCE.md): base colour,
# roughness, metallic and an OpenGL tangent-space normal map, projected
# triplanar with one 8 mm tile. Texture paths are relative to this file.
version: 1
seed: 7
part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 0.5}
defects:
  - {type: dent, depth_um: 50, radius_mm: 1.5}
refine: {max_edge_um: 30, margin_mm: 0.1}
material:
  type: principled
  metallic: 1.0
  roughness: 0.35
  textures:
    base_color: albedo.png
    roughness: roughness.png
    metallic: metallic.png
    normal: normal.png
    normal_convention: opengl
    mapping: triplanar
    scale_mm: 8
camera: {type: orthographic, field_of_view_mm: 16, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
  - {type: rect, center_mm: [0, 0, 60], look_at_mm: [0, 0, 0], width_mm: 30, height_mm: 30,
     radiance: 0.5}
render: {width: 256, height: 256, spp: 16, bounces: 0, threads: 0}
sensor: {enabled: true, bit_depth: 16}
