// fit_report.html of `flawforge fit-defects`: per real type, real crops
// beside synthetic crops before and after the fit, the statistics before and
// after (table and small SVG histograms), the fitted values and the real
// types no defect type models. One self-contained page (inline PNG and SVG).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/fit/defect_fit.h"

namespace flawforge::fit {

// What the page shows.
struct FitReportInput {
  // The fit (types, fitted values, unmodelled types); not owned.
  const FitDefectsResult* result = nullptr;
  // File names of the recipe and of the real folder or list.
  std::string recipe_name, real_name;
  // Per type of result->types: crops (8-bit BGR) of real defects and of
  // synthetic ones before and after.
  std::vector<std::vector<cv::Mat>> real_crops, before_crops, after_crops;
};

// The page as a string.
std::string RenderFitReportHtml(const FitReportInput& input);

}  // namespace flawforge::fit
