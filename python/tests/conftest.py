"""Shared recipes and scenes for the Python tests (no files outside the test's)."""

import pytest

SURFACE_RECIPE = """\
version: 1
seed: 11
count: 6
input:
  builtin: {finish: brushed, width: 128, height: 96, color: true}
  pixel_size_um: 40
generator: surface
surface:
  lights: [{azimuth_deg: 30, elevation_deg: 25, intensity: 1.0}]
  defects:
    - {type: pit, count: {choice: [0, 1, 2]}, depth_um: {uniform: [40, 90]}, radius_mm: {uniform: [0.3, 0.6]}}
    - {type: scratch, count: {choice: [0, 1]}}
patches: {size: 32, stride: 32, ng_min_pixels: 4}
split: {val_fraction: 0.3}
"""

SCENE = """\
version: 1
seed: 7
part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 1.0}
defects:
  - {type: dent, depth_um: 80, radius_mm: 2.0}
refine: {max_edge_um: 120, margin_mm: 0.1}
material: {type: principled, base_color: [0.8, 0.8, 0.8], metallic: 0.0, roughness: 0.9}
camera: {type: orthographic, field_of_view_mm: 16, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 6, elevation_deg: 45, irradiance: 1.0}
render: {width: 64, height: 64, spp: 4, bounces: 0, threads: 2}
sensor: {enabled: false}
"""


@pytest.fixture
def surface_recipe_text():
    return SURFACE_RECIPE


@pytest.fixture
def scene_text():
    return SCENE
