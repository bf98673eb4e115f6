# bench/ps_cycles_plate.sh with SCENE=bench/ps_cycles_groove.yaml: a deep dent (200 µm) and a V groove
# with 45° flanks (250 µm deep, 0.5 mm wide), where the metal lights itself; a nick at the edge.
version: 1
seed: 3
part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 0.5}
defects:
  - {type: dent, depth_um: 200, radius_mm: 1.0}
  - {type: scratch, section: V, depth_um: 250, width_mm: 0.5, length_mm: 6}
  - {type: nick, depth_um: 80, radius_mm: 0.6}
refine: {max_edge_um: 30, margin_mm: 0.1}
material: {type: principled, base_color: [0.8, 0.8, 0.8], metallic: 1.0, roughness: 0.35}
camera: {type: orthographic, field_of_view_mm: 21, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
render: {width: 512, height: 512, spp: 16, bounces: 0, threads: 0}
sensor: {enabled: false}
