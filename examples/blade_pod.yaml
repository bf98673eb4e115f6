# flawforge generate examples/blade_pod.yaml -o out/blade_pod
# flawforge tstr --synthetic out/blade_pod/imagefolder/train \
#     --real out/blade_pod/imagefolder/val -o out/blade_pod_tstr --preset cpu
# flawforge pod out/blade_pod_tstr/model --recipe examples/blade_pod.yaml \
#     --sweep depth_um=2:40:11 --per-value 12 -o out/blade_pod_pod
#
# The probability-of-detection example of docs/engineering.md: route 2's
# blade (examples/blade_photometric_stereo.yaml) under the rig
# `flawforge design-optics` found best for it (an 8-light ring at 60°),
# with at most one dent per sample and half the samples intact, so that a
# classifier trained on the normal maps sees both classes and each POD point
# is one dent of one depth. Depths 2-60 µm span the model's whole curve.
version: 1
seed: 4242
count: 400
split: {val_fraction: 0.25}

generator: optical
optical:
  part: {type: blade, naca: "2412", chord_mm: 16, span_mm: 24, twist_root_deg: 0,
         twist_tip_deg: 8, fillet_radius_mm: 2, platform_margin_mm: 4}
  defects:
    - type: dent
      region: pressure_side
      count: {choice: [0, 1]}
      depth_um: {uniform: [2, 60]}
      radius_mm: {uniform: [0.3, 1.0]}
  refine: {max_edge_um: 25, margin_mm: 0.1}
  material: {type: principled, base_color: [0.78, 0.77, 0.75], metallic: 1.0, roughness: 0.35}
  # Telecentric, 18 mm / 256 px ≈ 70 µm per pixel, as blade_photometric_stereo.yaml.
  camera: {type: orthographic, field_of_view_mm: 18, position_mm: [4, -100, 12],
           look_at_mm: [4, 0, 12], up: [0, 0, 1]}
  lights:
    - {type: ring, count: 8, elevation_deg: 60, irradiance: 1.0}
  render: {width: 256, height: 256, spp: 8, bounces: 0}
  sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
           read_noise_electrons: 2, bit_depth: 16}
  ps: {solver: material}

# Whole normal maps, one per sample: the judge cuts its own tiles.
writers:
  imagefolder: {unit: sample}
