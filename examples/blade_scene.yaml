# flawforge render examples/blade_scene.yaml -o out/blade_scene
# flawforge design-optics examples/blade_scene.yaml --space examples/blade_optics_space.yaml -o out/blade_optics
#
# One view of the procedural turbine blade of blade_photometric_stereo.yaml
# as a scene recipe: its pressure side with two dents of 10-50 µm per
# sample, machined metal, a telecentric lens (18 mm / 256 px ≈ 70 µm per
# pixel) and the 8-light ring at 45° of that recipe.
version: 1
seed: 2025
part: {type: blade, naca: "2412", chord_mm: 16, span_mm: 24, twist_root_deg: 0,
       twist_tip_deg: 8, fillet_radius_mm: 2, platform_margin_mm: 4}
defects:
  - type: dent
    region: pressure_side
    count: 2
    depth_um: {uniform: [10, 50]}
    radius_mm: {uniform: [0.4, 0.8]}
refine: {max_edge_um: 25, margin_mm: 0.1}
material: {type: principled, base_color: [0.78, 0.77, 0.75], metallic: 1.0, roughness: 0.35}
camera: {type: orthographic, field_of_view_mm: 18, position_mm: [4, -100, 12],
         look_at_mm: [4, 0, 12], up: [0, 0, 1]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
render: {width: 256, height: 256, spp: 8, bounces: 0, threads: 0}
sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
         read_noise_electrons: 2, bit_depth: 16}
