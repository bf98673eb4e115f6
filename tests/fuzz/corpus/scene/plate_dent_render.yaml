# flawforge render examples/plate_dent_render.yaml -o out/plate_dent
#
# A brushed-metal-like plate with one ~50 µm dent, seen by a telecentric lens
# under an 8-light ring at 45° elevation (a photometric-stereo rig).
version: 1
seed: 7
part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 0.5}
defects:
  - {type: dent, depth_um: 50, radius_mm: 1.5}
refine: {max_edge_um: 30, margin_mm: 0.1}
material: {type: principled, base_color: [0.91, 0.92, 0.92], metallic: 1.0, roughness: 0.35}
camera: {type: orthographic, field_of_view_mm: 16, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
render: {width: 256, height: 256, spp: 16, bounces: 0, threads: 0}
sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
         read_noise_electrons: 2, bit_depth: 16}
