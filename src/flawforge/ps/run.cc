#include "flawforge/ps/run.h"

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>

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

namespace {

// Labels of `path` (CV_32SC1) and their names: "intact" for 0, the types of a
// defects.json beside it (flawforge render's) for the others, else the number.
cv::Mat ReadRegions(const std::string& path, cv::Size size, std::map<int, std::string>* names) {
  const cv::Mat raw = image::Read(path);
  if (raw.channels() != 1 || (raw.depth() != CV_8U && raw.depth() != CV_16U)) {
    throw Error("the region labels are not a grey 8- or 16-bit image", path,
                "give one integer label per pixel (as flawforge render's defect_id.png)");
  }
  if (raw.size() != size) {
    throw Error("the region labels are " + std::to_string(raw.cols) + "x" +
                    std::to_string(raw.rows) + " but the images are " + std::to_string(size.width) +
                    "x" + std::to_string(size.height),
                path, "give the labels of this capture");
  }
  cv::Mat labels;
  raw.convertTo(labels, CV_32S);
  (*names)[0] = "intact";
  const fs::path defects = fs::path(path).parent_path() / "defects.json";
  if (fs::exists(defects)) {
    try {
      const auto j = nlohmann::json::parse(ReadFile(defects));
      for (const auto& d : j.at("defects")) {
        (*names)[d.at("id").get<int>() + 1] = d.at("type").get<std::string>();
      }
    } catch (const nlohmann::json::exception& e) {
      throw Error(std::string("cannot read the defect names: ") + e.what(), defects.string(),
                  "give flawforge render's defects.json, or remove it");
    }
  }
  return labels;
}

}  // namespace

PsRunResult RunPs(const PsRunOptions& options) {
  options.Check();
  const Capture capture = ReadCapture(options.input);
  // Read the ground truth before the solve, so a bad path fails fast.
  cv::Mat truth;
  if (!options.gt_path.empty()) truth = ReadNormals(options.gt_path);

  SolverOptions solver_options;
  std::optional<MaterialCalibration> calibration;
  solver_options.solver = options.solver;
  solver_options.threads = options.threads;
  if (options.solver == "material") {
    if (!options.material_path.empty()) {
      solver_options.material =
          std::make_shared<const render::Material>(LoadPsMaterial(options.material_path));
    } else if (!capture.material) {
      // No material given: fit one to the capture itself (self-calibration).
      calibration = CalibrateMaterial(capture, solver_options);
      solver_options.material = std::make_shared<const render::Material>(calibration->material);
    }
  }
  std::map<int, std::string> region_names;
  cv::Mat regions;
  if (!options.regions_path.empty()) {
    regions = ReadRegions(options.regions_path, capture.images[0].size(), &region_names);
  }
  const SolverResult solved = Solve(capture, solver_options);
  const cv::Mat& mask = solved.valid;
  const SolveReport report = ReportSolve(capture, solved, solver_options);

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
  // Why pixels have no normal, to look at: 128 no signal, 255 no fit.
  cv::Mat unsolved = cv::Mat::zeros(report.reason.size(), CV_8UC1);
  unsolved.setTo(128, report.reason == kUnsolvedDark);
  unsolved.setTo(255, report.reason == kUnsolvedNoFit);
  image::Write((out / "unsolved.png").string(), unsolved);

  PsRunResult result;
  result.num_lights = static_cast<int>(capture.images.size());
  result.solved_pixels = cv::countNonZero(mask);
  nlohmann::json j;
  j["solver"] = options.solver;
  j["num_lights"] = result.num_lights;
  j["mask_pixels"] = report.pixels;
  j["solved_pixels"] = report.solved;
  j["unsolved"] = {{"dark", report.dark}, {"no_fit", report.no_fit}};
  j["clipped_pixels"] = report.clipped;
  if (!truth.empty()) {
    if (truth.size() != solved.normal.size()) {
      throw Error("the ground-truth normals are " + std::to_string(truth.cols) + "x" +
                      std::to_string(truth.rows) + " but the images are " +
                      std::to_string(solved.normal.cols) + "x" + std::to_string(solved.normal.rows),
                  options.gt_path, "give the ground truth of this capture");
    }
    result.error = AngularError(solved.normal, truth, mask);
    j["mean_angular_error_deg"] = result.error->mean_deg;
    j["median_angular_error_deg"] = result.error->median_deg;
    j["pixels"] = result.error->pixels;
    j["ground_truth"] = options.gt_path;
  }
  if (!regions.empty()) {
    std::map<int, int64_t> count;
    for (int r = 0; r < regions.rows; ++r) {
      const int* lab = regions.ptr<int>(r);
      const uint8_t* in = capture.mask.empty() ? nullptr : capture.mask.ptr<uint8_t>(r);
      for (int x = 0; x < regions.cols; ++x) {
        if (in == nullptr || in[x] != 0) ++count[lab[x]];
      }
    }
    nlohmann::json list = nlohmann::json::array();
    for (const auto& [label, pixels] : count) {
      const cv::Mat here = regions == label;
      nlohmann::json e;
      e["label"] = label;
      e["name"] = region_names.count(label) ? region_names[label] : std::to_string(label);
      e["pixels"] = pixels;
      const int64_t solved_here = cv::countNonZero(here & mask);
      e["solved_pixels"] = solved_here;
      e["solved_fraction"] = static_cast<double>(solved_here) / static_cast<double>(pixels);
      e["unsolved"] = {{"dark", cv::countNonZero(here & (report.reason == kUnsolvedDark))},
                       {"no_fit", cv::countNonZero(here & (report.reason == kUnsolvedNoFit))}};
      if (!truth.empty() && solved_here > 0) {
        const AngularErrorStats err = AngularError(solved.normal, truth, here & mask);
        e["mean_angular_error_deg"] = err.mean_deg;
        e["median_angular_error_deg"] = err.median_deg;
      }
      list.push_back(e);
      result.regions.push_back({e["name"].get<std::string>(), pixels, solved_here,
                                e.value("mean_angular_error_deg", -1.0)});
    }
    j["regions"] = list;
    j["regions_file"] = options.regions_path;
  }
  if (calibration) {
    std::string note =
        "The material of " + options.input +
        ", fitted by flawforge ps to the capture itself (self-calibration:\n"
        "Principled base colour, metallic, roughness and specular level that minimise the\n"
        "material solver's misfit over " +
        std::to_string(calibration->pixels) + " pixels spread across the part's normals).";
    for (const std::string& line : calibration->log) note += "\n" + line;
    render::WriteMaterialFile((out / "material.yaml").string(), calibration->material, {}, note);
    j["material_calibration"] = {{"file", "material.yaml"},
                                 {"misfit", calibration->misfit},
                                 {"pixels", calibration->pixels},
                                 {"rounds", calibration->rounds},
                                 {"evaluations", calibration->evaluations},
                                 {"base_color", calibration->material.base_color[1]},
                                 {"metallic", calibration->material.metallic},
                                 {"roughness", calibration->material.roughness},
                                 {"specular_ior_level", calibration->material.specular_ior_level}};
  }
  WriteFileAtomic(out / "metrics.json", j.dump(2) + "\n");
  result.report = report;
  if (report.dark + report.no_fit > 0) {
    FF_LOG(Warning) << "ps: " << (report.dark + report.no_fit) << " of " << report.pixels
                    << " masked pixels have no normal: " << report.dark
                    << " without signal (brightest observation at or below the floor), "
                    << report.no_fit << " without a fit; unsolved.png shows where";
  }
  if (report.clipped > 0) {
    FF_LOG(Warning) << "ps: " << report.clipped
                    << " masked pixels have a clipped observation (code 65535): lower the "
                       "exposure so that highlights stay below the sensor's maximum";
  }
  FF_LOG(Info) << "ps: " << result.num_lights << " lights, " << result.solved_pixels
               << " pixels solved (" << options.solver << "), maps in " << out.string();
  return result;
}

}  // namespace flawforge::ps
