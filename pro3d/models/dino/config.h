#pragma once
// DINO detector configuration: the JSON in a weights file's "config" metadata, written by
// reference/export.py --dino (keys = reference/p3d_ref/dino.py DEFAULT_CONFIG). Every key is
// required except class_names and resize; every value is range-checked (InputError naming the
// source).
#include <array>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace p3d::dino {

struct DinoConfig {
    int num_classes = 91, d_model = 256, nheads = 8, num_levels = 4, enc_points = 4, dec_points = 4;
    int enc_layers = 6, dec_layers = 6, dim_feedforward = 2048, num_queries = 900, num_select = 300;
    int backbone_depth = 50, backbone_width = 64;
    std::vector<int> return_interm_indices{1, 2, 3};  // ResNet stages feeding input_proj (0 = layer1)
    int gn_groups = 32;
    float pe_temperature = 20.f;
    int dn_labelbook_size = 91;  // label_enc rows - 1 (DN only, unused at inference)
    int resize_short = 800, resize_max = 1333;  // resize_max <= 0: no cap
    std::array<float, 3> mean{0.485f, 0.456f, 0.406f}, std{0.229f, 0.224f, 0.225f};  // RGB
    // Resize filter: "pil_bilinear" (default; Pillow's antialiased bilinear, as DINO's own
    // transforms: torchvision F.resize on a PIL image) or "cv_linear" (cv::resize INTER_LINEAR).
    // Optional key (files exported before it existed get the default).
    std::string resize = "pil_bilinear";
    std::vector<std::string> class_names;  // empty or num_classes entries

    // Parses and validates; `source` names the file in error messages.
    static DinoConfig from_json(const nlohmann::json& j, const std::string& source);
    // Class name of label id c (its decimal id when the config has no names).
    std::string class_name(int c) const;
};

}  // namespace p3d::dino
