#include "flawforge/learn/model_spec.h"

#include "flawforge/util/error.h"

namespace flawforge::learn {

void ModelSpec::Check() const {
  FF_CHECK_OPTION(arch == "mobilenet_v2" || arch == "resnet_small" || arch == "resnet18", "arch",
                  "use mobilenet_v2, resnet_small or resnet18");
  FF_CHECK_OPTION(width > 0.0 && width <= 4.0, "width", "use a width multiplier in (0, 4]");
  FF_CHECK_OPTION(
      arch != "resnet18" || width == 1.0, "width",
      "the width multiplier applies to mobilenet_v2 and resnet_small only; leave it at 1.0");
  FF_CHECK_OPTION(in_channels == 1 || in_channels == 3, "channels",
                  "use 3 (colour images, normal maps) or 1 (grey images)");
  FF_CHECK_OPTION(num_classes >= 2, "num_classes", "use at least 2 classes");
  FF_CHECK_OPTION(dropout >= 0.0 && dropout < 1.0, "dropout", "use a dropout in [0, 1)");
}

nlohmann::json ToJson(const ModelSpec& spec) {
  return {{"arch", spec.arch},
          {"width", spec.width},
          {"in_channels", spec.in_channels},
          {"num_classes", spec.num_classes},
          {"dropout", spec.dropout}};
}

ModelSpec ModelSpecFromJson(const nlohmann::json& j, const std::string& where) {
  ModelSpec s;
  try {
    s.arch = j.at("arch").get<std::string>();
    s.width = j.at("width").get<double>();
    s.in_channels = j.at("in_channels").get<int>();
    s.num_classes = j.at("num_classes").get<int>();
    s.dropout = j.at("dropout").get<double>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("bad model description: ") + e.what(), where,
                "the model folder was not written by flawforge train, or is damaged");
  }
  try {
    s.Check();
  } catch (const Error& e) {
    throw e.WithWhere(where);
  }
  return s;
}

}  // namespace flawforge::learn
