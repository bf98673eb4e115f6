# flawforge fit-material examples/fit_material_cylinder.yaml \
#     --photo light_00.png --photo light_01.png --photo light_02.png --photo light_03.png \
#     -o out/fit/material.yaml
#
# The scene in which four photos were taken, one per light: a half cylinder
# (radius 8 mm) seen side-on by a telecentric camera, so that the surface
# normals sweep across the image, and four directional lights. The material
# below is the fit's starting point; `fit:` says what to fit and how
# (docs/fitting.md). bench/fit_material_bench renders "photos" of a known
# material in this scene and fits them.
version: 1
seed: 3
part: {type: cylinder, radius_mm: 8, length_mm: 16, angle_deg: 180, wall: outer,
       edge_length_mm: 0.5}
material: {type: principled, base_color: [0.4, 0.4, 0.4], metallic: 0.3, roughness: 0.7,
           specular_ior_level: 0.5, anisotropic: 0.0}
camera: {type: orthographic, width_px: 256, height_px: 256, field_of_view_mm: 18,
         position_mm: [0, 100, 0], look_at_mm: [0, 0, 0], up: [0, 0, 1]}
lights:
  - {type: directional, azimuth_deg: 0, elevation_deg: 40, irradiance: 2}
  - {type: directional, azimuth_deg: 180, elevation_deg: 65, irradiance: 2}
  - {type: directional, azimuth_deg: 90, elevation_deg: 50, irradiance: 2}
  - {type: directional, azimuth_deg: 0, elevation_deg: 90, irradiance: 1}
render: {spp: 4, bounces: 0, threads: 2}
