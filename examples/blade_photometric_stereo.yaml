# flawforge generate examples/blade_photometric_stereo.yaml -o out/blade_ps
#
# Route 2 (paper §3.1, §5): a procedural turbine blade with dents, scratches
# and nicks of 5-100 µm drawn per sample, seen by a telecentric lens facing
# the pressure side under an 8-light ring at 45° elevation; each sample's
# eight captures go through the sensor model and material-aware photometric
# stereo (the BSDF of `material:` fitted per pixel), and the
# sample image is the solved normal map ((n + 1) / 2, RGB = x, y, z, 16 bit).
# Patches of 200 × 200 px are labelled OK / NG with a depth index.
version: 1
seed: 2025
count: 20

generator: optical
optical:
  # A small blade (16 mm chord, 24 mm span) so the view covers the whole chord.
  part: {type: blade, naca: "2412", chord_mm: 16, span_mm: 24, twist_root_deg: 0,
         twist_tip_deg: 8, fillet_radius_mm: 2, platform_margin_mm: 4}
  defects:
    - type: dent
      region: pressure_side
      count: {choice: [1, 2, 3]}
      depth_um: {uniform: [5, 100]}
      radius_mm: {uniform: [0.3, 1.0]}
    - type: scratch
      region: pressure_side
      count: {choice: [0, 1, 2]}
      depth_um: {uniform: [5, 100]}
      width_mm: {uniform: [0.15, 0.4]}
      length_mm: {uniform: [2, 6]}
    # Nicks are chips on sharp edges. This NACA section has a round leading edge
    # (its only sharp edges lie at the tip, outside the view) and a sharp trailing
    # edge along the whole span, inside the view (x = 11..12 mm): chip that one.
    - type: nick
      count: {choice: [0, 1, 2]}
      region: trailing_edge
      depth_um: {uniform: [5, 100]}
      radius_mm: {uniform: [0.3, 0.6]}
  refine: {max_edge_um: 25, margin_mm: 0.1}
  # A machined metal finish. Lambertian photometric stereo is biased on glossy
  # metal; `ps: {solver: material}` below fits this material's own BSDF instead
  # (rendered with `flawforge render` and solved with `ps --gt`, with the sensor
  # noise below, this view gives a mean normal error of 0.44° (median 0.13°) with
  # the material solver, 36° lambertian and 46° robust).
  material: {type: principled, base_color: [0.78, 0.77, 0.75], metallic: 1.0, roughness: 0.35}
  # Telecentric, looking along +y at the pressure side (the blade's -y face),
  # centred on mid chord (x = 4 mm) and mid span (z = 12 mm): 18 mm / 256 px ≈ 70 µm per pixel.
  camera: {type: orthographic, field_of_view_mm: 18, position_mm: [4, -100, 12],
           look_at_mm: [4, 0, 12], up: [0, 0, 1]}
  lights:
    - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
  render: {width: 256, height: 256, spp: 8, bounces: 0}
  sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
           read_noise_electrons: 2, bit_depth: 16}
  ps: {solver: material}

patches: {size: 200, stride: 28, ng_min_pixels: 20, ng_min_depth_um: 5,
          depth_bins_um: [10, 20, 40, 60, 80]}
# No `writers:` section: the default writer set (coco, imagefolder, mvtec) with its defaults.
