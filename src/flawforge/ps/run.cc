#include "flawforge/ps/run.h"

#include <nlohmann/json.hpp>

#include "flawforge/image/io.h"
#include "flawforge/ps/capture.h"
#include "flawforge/ps/curvature.h"
#include "flawforge/ps/integrate.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"

namespace flawforge::ps {

void PsRunOptions::Check() const {
  FF_CHECK_OPTION(!input.empty(), "input", "give the capture folder");
  FF_CHECK_OPTION(!output_dir.empty(), "output_dir", "give the output folder with -o");
  FF_CHECK_OPTION(solver == "lambertian" || solver == "robust" || solver == "material", "solver",
                  "use --solver lambertian, robust or material");
  if (!material_path.empty() && solver != "material") {
    throw Error("--material is only used by --solver material (the solver is '" + solver + "')",
                material_path, "add --solver material, or drop --material");
  }
  FF_CHECK_OPTION(pixel_size_um >= 0.0, "pixel_size_um",
                  "give the pixel size on the part in micrometres (> 0)");
  FF_CHECK_OPTION(integrator == "poisson" || integrator == "frankot_chellappa", "integrator",
                  "use poisson or frankot_chellappa");
  FF_CHECK_OPTION(irregularity_sigma_px > 0.0, "irregularity_sigma_px", "use a sigma > 0 pixels");
}

PsRunResult RunPs(const PsRunOptions& options) {
  options.Check();
  const Capture capture = ReadCapture(options.input);
  // Read the ground truth before the solve, so a bad path fails fast.
  cv::Mat truth;
  if (!options.gt_path.empty()) truth = ReadNormals(options.gt_path);

  SolverOptions solver_options;
  solver_options.solver = options.solver;
  solver_options.threads = options.threads;
  if (options.solver == "material") {
    if (!options.material_path.empty()) {
      solver_options.material =
          std::make_shared<const render::Material>(LoadPsMaterial(options.material_path));
    } else if (!capture.material) {
      throw Error("--solver material needs the part's material", options.input,
                  "give --material FILE (a material file as fit-material writes, or a scene "
                  "recipe with 'material:'), or add 'material:' to the capture's rig.yaml");
    }
  }
  const SolverResult solved = Solve(capture, solver_options);
  const cv::Mat& mask = solved.valid;

  IntegrateOptions integrate;
  integrate.method = options.integrator;
  integrate.pixel_size_um = options.pixel_size_um;
  const cv::Mat height = HeightFromNormals(solved.normal, mask, integrate);
  CurvatureOptions curvature_options;
  curvature_options.pixel_size = options.pixel_size_um;
  const CurvatureMaps curvature = ComputeCurvature(height, mask, curvature_options);
  const cv::Mat irregularity = LocalIrregularity(height, mask, options.irregularity_sigma_px);

  const fs::path out(options.output_dir);
  WriteNormalPng((out / "normal.png").string(), solved.normal);
  WriteNormalExr((out / "normal.exr").string(), solved.normal);
  image::Write((out / "albedo.exr").string(), solved.albedo);
  image::Write((out / "height.exr").string(), height);
  image::Write((out / "curvature_mean.exr").string(), curvature.mean);
  image::Write((out / "curvature_gauss.exr").string(), curvature.gauss);
  image::Write((out / "irregularity.exr").string(), irregularity);
  image::Write((out / "confidence.exr").string(), solved.confidence);
  image::Write((out / "residual.exr").string(), solved.residual);

  PsRunResult result;
  result.num_lights = static_cast<int>(capture.images.size());
  result.solved_pixels = cv::countNonZero(mask);
  if (!truth.empty()) {
    if (truth.size() != solved.normal.size()) {
      throw Error("the ground-truth normals are " + std::to_string(truth.cols) + "x" +
                      std::to_string(truth.rows) + " but the images are " +
                      std::to_string(solved.normal.cols) + "x" + std::to_string(solved.normal.rows),
                  options.gt_path, "give the ground truth of this capture");
    }
    result.error = AngularError(solved.normal, truth, mask);
    nlohmann::json j;
    j["mean_angular_error_deg"] = result.error->mean_deg;
    j["median_angular_error_deg"] = result.error->median_deg;
    j["pixels"] = result.error->pixels;
    j["solver"] = options.solver;
    j["num_lights"] = result.num_lights;
    j["ground_truth"] = options.gt_path;
    WriteFileAtomic(out / "metrics.json", j.dump(2) + "\n");
  }
  FF_LOG(Info) << "ps: " << result.num_lights << " lights, " << result.solved_pixels
               << " pixels solved (" << options.solver << "), maps in " << out.string();
  return result;
}

}  // namespace flawforge::ps
