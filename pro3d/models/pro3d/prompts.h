#pragma once
// 2D prompts for Pro3D: boxes from any 2D detector, read from JSON or handed in through the API,
// validated and mapped into the 3D branch's network input.
//
// JSON (the file `pro3d detect2d` writes is accepted as is):
//   {"detections": [{"box": [x0, y0, x1, y1], "class_name": "car" | "class_id": 0, "score": 0.9}, ...]}
// or a bare array of such objects. Boxes in original-image pixels. "class_name" is looked up in
// the model's prompt classes; "class_id" indexes them; "score" is optional (default 1).
// Rules (docs/pro3d.md, "Prompts"): every number finite; x1 > x0 and y1 > y0; a box is clipped to
// the image, and a box with no area inside the image is an error; at most kMaxPrompts prompts.
#include <string>
#include <vector>

namespace p3d {

constexpr int kMaxPrompts = 512;

struct Prompt2D {
    float x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // original-image pixels, clipped to the image
    int class_id = 0;                      // index into the model's prompt classes
    float score = 1;
};

// Parses and validates a prompts JSON file; InputError "<path>: ..." naming the entry and problem.
std::vector<Prompt2D> read_prompts_json(const std::string& path, const std::vector<std::string>& classes, int img_w,
                                        int img_h);
// Parses JSON text (`where` names it in errors).
std::vector<Prompt2D> parse_prompts_json(const std::string& text, const std::string& where,
                                         const std::vector<std::string>& classes, int img_w, int img_h);
// Validates prompts handed in directly (same rules), clipping in place.
void validate_prompts(std::vector<Prompt2D>& p, const std::string& where, int num_classes, int img_w, int img_h);

}  // namespace p3d
