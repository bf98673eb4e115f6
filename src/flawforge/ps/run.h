// `flawforge ps`: photometric stereo on a capture folder, writing the normal,
// albedo, height, curvature, irregularity and confidence maps.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "flawforge/ps/normal_io.h"
#include "flawforge/ps/solver.h"

namespace flawforge::ps {

// What `flawforge ps` does.
struct PsRunOptions {
  // Capture: a DiLiGenT-layout folder, a folder with rig.yaml, or a rig .yaml file.
  std::string input;
  // Output folder (created if absent; files in it are replaced).
  std::string output_dir;
  // Normal solver: "lambertian", "robust" or "material".
  std::string solver = "lambertian";
  // Material file for solver "material" (material_solver.h's LoadPsMaterial);
  // empty: the capture's rig.yaml `material:`.
  std::string material_path;
  // Ground-truth normals (.png, .exr, .pfm, .mat) to score against; empty: none.
  std::string gt_path;
  // Region labels (a grey 8- or 16-bit image of the capture's size, one
  // integer label per pixel, as `flawforge render`'s defect_id.png: 0 = no
  // defect, k = instance k - 1) to report solved pixels, reasons and errors
  // per region in metrics.json; a defects.json beside it names the labels.
  // Empty: none.
  std::string regions_path;
  // Pixel size on the part in micrometres (heights in um); 0: heights in pixels.
  double pixel_size_um = 0.0;
  // Height integrator: "poisson" or "frankot_chellappa".
  std::string integrator = "poisson";
  // Gaussian sigma of the irregularity map's trend, in pixels.
  double irregularity_sigma_px = 8.0;
  // Worker threads; <= 0 means all cores.
  int threads = 0;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const;
};

// What a run produced.
struct PsRunResult {
  // Images read (one per light).
  int num_lights = 0;
  // Pixels with a solved normal.
  int64_t solved_pixels = 0;
  // Masked pixels, why the unsolved ones are, and clipped ones.
  SolveReport report;
  // Per region of PsRunOptions::regions_path, by label.
  struct Region {
    std::string name;
    int64_t pixels = 0, solved = 0;
    double mean_error_deg = -1.0;  // -1: no ground truth
  };
  std::vector<Region> regions;
  // Against --gt, when given.
  std::optional<AngularErrorStats> error;
};

// Runs photometric stereo as `flawforge ps` does; throws flawforge::Error on
// bad input.
PsRunResult RunPs(const PsRunOptions& options);

}  // namespace flawforge::ps
