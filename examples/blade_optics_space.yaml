# flawforge design-optics examples/blade_scene.yaml --space examples/blade_optics_space.yaml -o out/blade_optics
#
# Which rig shows 10-50 µm dents on the blade best in the raw captures: an
# 8-light ring at 30°, 45° or 60°, or a dome (docs/engineering.md).
version: 1
samples: 4
processing: raw
cnr_threshold: 3
lights:
  type: [ring, dome]
  elevation_deg: [30, 45, 60]
