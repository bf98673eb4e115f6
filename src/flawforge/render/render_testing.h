// Test helpers shared by the render tests.
#pragma once

#include <cmath>
#include <cstdint>

#include "flawforge/geometry/mesh.h"
#include "flawforge/render/math.h"

namespace flawforge::render::testing {

// A UV sphere of radius `r` about the origin with exact (analytic) normals,
// counter-clockwise seen from outside.
inline geometry::TriangleMesh Sphere(float r, int segments, int rings) {
  geometry::TriangleMesh m;
  for (int i = 0; i <= rings; ++i) {
    const float theta = kPi * i / rings;
    for (int j = 0; j <= segments; ++j) {
      const float phi = 2.0f * kPi * j / segments;
      const Vec3f n(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                    std::cos(theta));
      m.positions.push_back(r * n);
      m.normals.push_back(n);
    }
  }
  const auto id = [&](int i, int j) { return static_cast<uint32_t>(i * (segments + 1) + j); };
  for (int i = 0; i < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      if (i > 0) m.triangles.push_back({id(i, j), id(i + 1, j), id(i, j + 1)});
      if (i < rings - 1) m.triangles.push_back({id(i, j + 1), id(i + 1, j), id(i + 1, j + 1)});
    }
  }
  return m;
}

}  // namespace flawforge::render::testing
