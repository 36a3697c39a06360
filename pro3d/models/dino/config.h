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

// ViT backbone + SimpleFeaturePyramid (config "backbone": "vit"; keys vit_*, docs/dino.md "ViT
// backbone"). Defaults = ViT-S/16 with the detrex/ViTDet pyramid (2, 1, 0.5) + max-pool p6.
struct VitConfig {
    int patch = 16, dim = 384, depth = 12, heads = 6, mlp_dim = 1536;
    int pretrain_grid = 14;       // pos_embed table = 1 (cls slot) + grid^2 rows
    bool use_cls_token = false;   // prepend cls_token (+ pos slot 0) to the sequence, dropped at the output
    bool final_norm = false;      // a LayerNorm after the last block (net.norm)
    std::vector<float> scale_factors{2.f, 1.f, 0.5f};  // strictly decreasing, from {4, 2, 1, 0.5}
    bool top_maxpool = true;      // vit_top_block "maxpool": p_last -> max_pool2d(k 1, s 2) as one more level
    int sfp_channels = 256;
    // Pyramid levels handed to input_proj.
    int levels() const { return (int)scale_factors.size() + (top_maxpool ? 1 : 0); }
    // Parses the vit_* keys (all required); `source` names the file in error messages.
    static VitConfig from_json(const nlohmann::json& j, const std::string& source);
};

struct DinoConfig {
    int num_classes = 91, d_model = 256, nheads = 8, num_levels = 4, enc_points = 4, dec_points = 4;
    int enc_layers = 6, dec_layers = 6, dim_feedforward = 2048, num_queries = 900, num_select = 300;
    // "resnet" (default, optional key: backbone_depth / backbone_width / return_interm_indices)
    // or "vit" (the vit_* keys, `vit`; the ResNet keys are then optional and ignored).
    std::string backbone = "resnet";
    VitConfig vit;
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

    bool is_vit() const { return backbone == "vit"; }
    // Number of backbone maps feeding input_proj (ResNet stages or pyramid levels).
    int backbone_levels() const { return is_vit() ? vit.levels() : (int)return_interm_indices.size(); }
    // Parses and validates; `source` names the file in error messages.
    static DinoConfig from_json(const nlohmann::json& j, const std::string& source);
    // Class name of label id c (its decimal id when the config has no names).
    std::string class_name(int c) const;
};

}  // namespace p3d::dino
