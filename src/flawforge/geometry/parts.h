// Procedural parts and the `part:` recipe section.
//
//   part: {type: plate, width_mm: 60, height_mm: 40, thickness_mm: 2, edge_length_mm: 0.5}
//   part: {type: cylinder, radius_mm: 25, length_mm: 40, angle_deg: 120, wall: inner}
//   part: {type: blade, naca: "2412", chord_mm: 40, span_mm: 80, twist_tip_deg: 25}
//   part: {type: mesh, path: blade.stl, units: m, placement: {rotation_deg: [90, 0, 0]}}
//
// Frames: a plate lies in z = 0 with its inspected face up (+z); a cylinder's
// axis is z, its angular span centred on +y; a blade stacks its sections along
// +z (root at z = 0 on the platform's top face), chord along +x from the
// leading edge, the quarter-chord point on the z axis.
#pragma once

#include <string>

#include "flawforge/geometry/mesh.h"
#include "flawforge/geometry/mesh_io.h"
#include "flawforge/recipe/dict.h"

namespace flawforge::geometry {

// A rectangular plate (a sheet, or a box when it has a thickness).
struct PlateOptions {
  // Size along x, mm.
  double width_mm = 50.0;
  // Size along y, mm.
  double height_mm = 50.0;
  // Thickness below z = 0, mm; 0 makes a single sheet (top face only).
  double thickness_mm = 0.0;
  // Target triangle edge length, mm.
  double edge_length_mm = 0.5;
  void Check() const;
};

// A section of a cylinder wall (a pipe seen from inside or outside).
struct CylinderOptions {
  // Radius, mm.
  double radius_mm = 25.0;
  // Length along the axis (z), mm; centred on z = 0.
  double length_mm = 50.0;
  // Angular span, degrees (360: a full tube), centred on +y.
  double angle_deg = 90.0;
  // "outer" (normals away from the axis) or "inner" (normals toward the axis).
  std::string wall = "outer";
  // Target triangle edge length, mm.
  double edge_length_mm = 0.5;
  void Check() const;
};

// A turbine-like blade: NACA 4-digit sections, linear twist, a root fillet
// blending into a rectangular platform. Regions: suction_side, pressure_side,
// leading_edge, trailing_edge, fillet, tip, platform.
struct BladeOptions {
  // NACA 4-digit code "MPTT": max camber M% at P/10 of the chord, thickness TT%.
  std::string naca = "2412";
  // Chord length, mm.
  double chord_mm = 40.0;
  // Span from the platform's top face to the tip, mm.
  double span_mm = 80.0;
  // Twist at the root, degrees (about z, through the quarter chord).
  double twist_root_deg = 0.0;
  // Twist at the tip, degrees; linear from root to tip.
  double twist_tip_deg = 20.0;
  // Radius of the fillet between blade and platform, mm (0: a sharp junction).
  double fillet_radius_mm = 3.0;
  // Platform extent beyond the fillet's footprint on each side, mm.
  double platform_margin_mm = 8.0;
  // Platform thickness, mm.
  double platform_thickness_mm = 5.0;
  // Segments along each side of the airfoil (cosine-spaced, dense at the edges).
  int chord_segments = 128;
  // Segments along the span above the fillet.
  int span_segments = 160;
  // Segments around the fillet's quarter circle.
  int fillet_segments = 12;
  // Rings of the platform's top face between fillet and rim.
  int platform_rings = 8;
  // If > 0, overrides chord_segments and span_segments to reach this edge length, mm.
  double edge_length_mm = 0.0;
  // Chord fraction at each end labelled leading_edge / trailing_edge.
  double edge_region_fraction = 0.05;
  void Check() const;
};

// NACA 4-digit thickness, camber and their slope at chord fraction x in [0, 1]
// (closed trailing edge: -0.1036 x⁴).
struct NacaSection {
  double camber = 0.0;     // yc / chord
  double slope = 0.0;      // dyc/dx
  double thickness = 0.0;  // half thickness yt / chord
};
NacaSection EvalNaca(const std::string& code, double x);

// Builds a plate (region "top", and "bottom", "side" with a thickness).
TriangleMesh MakePlate(const PlateOptions& options);
// Builds a cylinder section (region "wall").
TriangleMesh MakeCylinder(const CylinderOptions& options);
// Builds a blade with platform; watertight.
TriangleMesh MakeBlade(const BladeOptions& options);

// The `part:` section: one of the procedural parts or a mesh file, and a placement.
struct PartOptions {
  // plate, cylinder, blade or mesh.
  std::string type = "plate";
  // Plate parameters (type: plate).
  PlateOptions plate;
  // Cylinder parameters (type: cylinder).
  CylinderOptions cylinder;
  // Blade parameters (type: blade).
  BladeOptions blade;
  // Mesh file (type: mesh), resolved against the recipe's folder if relative.
  std::string mesh_path;
  // How to read the mesh file (units, crease angle, limits).
  MeshReadOptions read;
  // Placement in the world, applied after building or reading.
  Placement placement;
  void Check() const;
};

// Reads a `part:` mapping (every key read, options checked with locations).
PartOptions ParsePart(const recipe::Dict& dict);
// Builds or reads the part and applies its placement.
TriangleMesh MakePart(const PartOptions& options);

}  // namespace flawforge::geometry
