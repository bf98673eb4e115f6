# Route 1 with the user's own real defects as exemplars: each defect entry
# takes the real defects of one type (photos with masks, as `fit-defects
# --real` reads them), cuts them out along their masks with a few pixels
# around, flips them (at their own scale: resampling would smooth their grain),
# matches their brightness to where they go and blends them into the good photos. Breaks and frays touch the tile's border in
# their photos and are set against a border again. Half the samples stay
# defect-free, so the good photos alone give a balanced OK/NG dataset.
#
# Put your photos of good tiles in photos/ and your few real defects in
# real/<Type>/NAME.jpg with NAME.png masks beside this file (or edit the paths).
version: 1
seed: 14
count: 1200

input:
  images: photos/*.png              # relative to this recipe's folder
  color_space: srgb
  pixel_size_um: 100
  foreground: none                  # the tile fills the image: its outline is the image border

generator: surface
surface:
  defect_free_fraction: 0.5
  # Exemplars carry their own shading; the light matters only for depth defects.
  lights:
    - {azimuth_deg: 90, elevation_deg: 40, intensity: 1.0}
  defects:                          # a type mix: each defective sample takes one entry
    - {type: exemplar, name: crack, real: real, real_types: [Crack], weight: 1}

patches: {size: 128, stride: 96, ng_min_pixels: 10, keep_ok: 0.2}
writers: {imagefolder: {}}
