version: 1
seed: 5
count: 4
input:
  builtin: {finish: brushed, width: 96, height: 96}
  pixel_size_um: 40
generator: surface
surface:
  lights:
    - {azimuth_deg: 30, elevation_deg: 20, intensity: 1.0}
  defects:
    - type: pit
      count: 1
      depth_um: 60
      radius_mm: 0.3
patches: {size: 48, stride: 48}
