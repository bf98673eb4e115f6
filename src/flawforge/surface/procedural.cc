// Placeholder until the procedural finishes land.
#include "flawforge/surface/input.h"

namespace flawforge::surface {
cv::Mat MakeProceduralSurface(const ProceduralOptions& o, Rng& rng) {
  cv::Mat out(o.height, o.width, CV_32FC1);
  for (int y = 0; y < o.height; ++y)
    for (int x = 0; x < o.width; ++x) out.at<float>(y, x) = static_cast<float>(o.base_level + 0.02 * rng.Normal());
  return out;
}
}  // namespace flawforge::surface
