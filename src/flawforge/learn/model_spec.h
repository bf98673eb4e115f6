// What a judge classifier is, without libtorch: the architecture and its
// input, as written to model.json.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace flawforge::learn {

struct ModelSpec {
  // "mobilenet_v2", "resnet_small" (a small plain ResNet for CPUs) or "resnet18".
  std::string arch = "mobilenet_v2";
  // Width multiplier of mobilenet_v2 and resnet_small (channels rounded to
  // multiples of 8); 1.0 for ResNet-18.
  double width = 1.0;
  // Input channels: 3 for colour images and normal maps, 1 for grey images.
  int in_channels = 3;
  // Output classes (2 for OK / NG).
  int num_classes = 2;
  // Dropout before the classifier (MobileNetV2: 0.2; ResNet-18: 0).
  double dropout = 0.2;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

nlohmann::json ToJson(const ModelSpec& spec);
// Throws flawforge::Error naming `where` on a missing or bad key.
ModelSpec ModelSpecFromJson(const nlohmann::json& j, const std::string& where);

}  // namespace flawforge::learn
