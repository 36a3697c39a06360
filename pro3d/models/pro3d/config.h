#pragma once
// Pro3DConfig: every BevHeightConfig key plus the Pro3D keys of docs/pro3d.md ("Config keys"),
// one flat JSON object. Presets (reference/p3d_ref/pro3d_model.py): "pro3d_r101" (default:
// BEVHeight's r101_256x256 with functionality tasks, min_radius [4, 0.85, 0.175]) and
// "pro3d_tiny" (the goldens' size).
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pro3d/models/bev/model.h"

namespace p3d {

enum class PromptPe { fourier, linear };
enum class ClassToken { embed, id };
enum class FusionMode { joint, per_prompt };
enum class BevEncoderKind { single_conv, resnet_fpn };

struct Pro3DConfig {
    BevHeightConfig bev;  // the BEVHeight keys (tasks = the head's tasks)
    bool use_prior = true;  // from_json / preset keep bev.use_prior equal to it
    std::vector<std::string> prompt_classes = {"car",     "truck",      "van",          "bus",       "pedestrian",
                                               "cyclist", "tricyclist", "motorcyclist", "barrowlist"};
    PromptPe prompt_pe = PromptPe::fourier;
    bool prompt_half_pixel = true;
    ClassToken class_token = ClassToken::embed;
    int fusion_heads = 8, fusion_downsample = 2, fusion_mlp = 2048;
    FusionMode fusion_mode = FusionMode::joint;
    BevEncoderKind bev_encoder = BevEncoderKind::single_conv;
    int bev_conv_out = 64;
    // group name (a head class of bev.tasks) -> the prompt classes it supports
    std::map<std::string, std::vector<std::string>> class_groups = {
        {"vehicle", {"car", "van", "truck", "bus"}},
        {"cyclist", {"cyclist", "tricyclist", "motorcyclist", "barrowlist"}},
        {"pedestrian", {"pedestrian"}}};
    double link_iou = 0.3;

    // derived
    int d() const { return bev.img_neck_out * (int)bev.img_neck_strides.size(); }  // token width
    int img_in_channels() const { return use_prior ? 6 : 3; }
    int num_classes() const { return (int)prompt_classes.size(); }
    // Per prompt class index: the global head label (position in the flattened tasks) of its group.
    std::vector<int> group_labels() const;

    static Pro3DConfig preset(const std::string& name);
    // JSON -> config; key "preset" picks the base, the other keys override it; unknown keys and
    // bad values throw InputError("<where>: config key '<key>': <problem>").
    static Pro3DConfig from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
};

}  // namespace p3d
