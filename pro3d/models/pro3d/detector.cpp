#include "pro3d/models/pro3d/detector.h"

#include <algorithm>
#include <chrono>

#include "engine/check.h"
#include "pro3d/models/bev/frame_util.h"
#include "weights_io/weight_store.h"

namespace p3d {

LabelExportConfig pro3d_label_export(CalibFormat fmt) {
    LabelExportConfig c = fmt == CalibFormat::rope3d ? LabelExportConfig::rope3d() : LabelExportConfig::dair();
    for (const char* k : {"cyclist", "tricyclist", "motorcyclist", "barrowlist"}) c.class_map[k] = "Cyclist";
    c.class_map["vehicle"] = "Car";
    return c;
}

std::shared_ptr<const Pro3DWeights> Pro3DWeights::load(const std::string& path, CalibFormat fmt, bool exact,
                                                       WinoWeights wino, const std::string& det2d, Precision prec) {
    auto w = std::make_shared<Pro3DWeights>();
    w->file = TensorFile::open(path);
    if (w->file.meta("graph") != "pro3d")
        throw_input(path, ": metadata graph is '", w->file.meta("graph"), "', expected 'pro3d' (export.py --pro3d)");
    w->exact = exact;
    {
        WeightStore ws(w->file);
        ws.wino_weights = wino;
        ws.precision = prec;
        w->model.load(ws);
    }
    const BevHeightConfig& bc = w->model.config().bev;
    PreprocessConfig pc = PreprocessConfig::from_json(meta_json(w->file, "preprocess"), path + " (metadata 'preprocess')");
    pc.final_h = bc.final_h;
    pc.final_w = bc.final_w;
    pc.validate(path);
    w->pre = pc;
    w->decode = bc.decode();
    w->label_export = pro3d_label_export(fmt);
    nlohmann::json ej = meta_json(w->file, "label_export");
    if (!ej.empty())
        w->label_export = LabelExportConfig::from_json(ej, path + " (metadata 'label_export')", w->label_export);
    w->group_label = w->model.config().group_labels();
    if (!det2d.empty()) {
        w->dino = dino::DinoWeights::load(det2d, wino, exact, prec);
        const std::vector<std::string>& pcs = w->model.config().prompt_classes;
        int mapped = 0;
        for (int c = 0; c < w->dino->cfg.num_classes; ++c) {
            auto it = std::find(pcs.begin(), pcs.end(), w->dino->cfg.class_name(c));
            w->dino_to_prompt.push_back(it == pcs.end() ? -1 : (int)(it - pcs.begin()));
            mapped += it != pcs.end();
        }
        if (mapped == 0)
            throw_input(det2d, ": none of the 2D detector's classes is a prompt class of ", path);
    }
    w->file.unmap();  // every weight is copied: the file may change from here on
    return w;
}

Pro3DDetector::Pro3DDetector(const std::string& path, CalibFormat fmt, bool exact, WinoWeights wino,
                             const std::string& det2d)
    : Pro3DDetector(Pro3DWeights::load(path, fmt, exact, wino, det2d)) {}

Pro3DDetector::Pro3DDetector(std::shared_ptr<const Pro3DWeights> w)
    : w_(std::move(w)), pre_(w_->pre), decoder_(w_->decode) {
    ctx_.exact = w_->exact;
    img_ = Tensor::empty({1, 3, w_->pre.final_h, w_->pre.final_w});
    prior_.init(w_->pre.final_h, w_->pre.final_w);
    if (w_->dino) dino_.emplace(w_->dino);
}

void Pro3DDetector::run(const cv::Mat& bgr, const cv::Mat* prior, const CameraModel& cam,
                        const std::vector<Prompt2D>* prompts, Pro3DFrameResult& out, const std::string& where,
                        const std::string& prior_name) {
    const Pro3DConfig& cfg = w_->model.config();
    const Pro3DModel& model = w_->model;
    const PreprocessConfig& pc = pre_.config();
    auto t0 = std::chrono::steady_clock::now();
    ScenePriorInput::check(cfg.use_prior, bgr, prior, where, prior_name);
    plan_.update(cam, pre_.aug(), cfg.bev.grid());
    pre_.run(bgr, img_.data(), where);
    const Tensor* prior_t = prior_.preprocess(prior, pre_, where);
    out.ms_preprocess = ms_since(t0);
    prior_.drift(bgr, prior, drift_interval, out.drift);

    // prompts in original-image pixels
    t0 = std::chrono::steady_clock::now();
    out.prompts.clear();
    if (prompts) {
        out.prompts = *prompts;
        validate_prompts(out.prompts, where_.assign(where).append(" (prompts)"), cfg.num_classes(), pc.src_w, pc.src_h);
    } else {
        if (!dino_) throw_input(where, ": a Pro3D model needs 2D prompts (--prompts) or a 2D detector (--detector2d)");
        dino_->run(bgr, score_threshold_2d, dets_, where, ctx_);  // one activation pool for both stages
        for (const dino::Detection2D& d : dets_) {
            const int c = w_->dino_to_prompt[(size_t)d.class_id];
            if (c < 0 || (int)out.prompts.size() == kMaxPrompts) continue;
            // a detection with no area inside the image (degenerate box) is no prompt; user prompts
            // with one are an error (validate_prompts)
            if (!(std::min(d.x1, (float)pc.src_w) > std::max(d.x0, 0.f) && std::min(d.y1, (float)pc.src_h) > std::max(d.y0, 0.f)))
                continue;
            out.prompts.push_back({d.x0, d.y0, d.x1, d.y1, c, d.score});
        }
        validate_prompts(out.prompts, where_.assign(where).append(" (2D detections)"), cfg.num_classes(), pc.src_w,
                         pc.src_h);
    }
    out.ms_detect2d = ms_since(t0);

    // network-input pixels through the frame's ida (resize, then crop)
    const int K = (int)out.prompts.size();
    const ImageAug& aug = pre_.aug();
    const std::vector<int>& glabel = w_->group_label;
    boxes_net_.resize((size_t)K * 4);
    classes_.resize((size_t)K);
    groups_.resize((size_t)K);
    orig_.resize((size_t)K * 4);
    for (int k = 0; k < K; ++k) {
        const Prompt2D& p = out.prompts[(size_t)k];
        const float r = (float)aug.resize;
        boxes_net_[(size_t)k * 4 + 0] = p.x0 * r - (float)aug.crop_x0;
        boxes_net_[(size_t)k * 4 + 1] = p.y0 * r - (float)aug.crop_y0;
        boxes_net_[(size_t)k * 4 + 2] = p.x1 * r - (float)aug.crop_x0;
        boxes_net_[(size_t)k * 4 + 3] = p.y1 * r - (float)aug.crop_y0;
        const float o[4] = {p.x0, p.y0, p.x1, p.y1};
        std::copy(o, o + 4, orig_.begin() + (size_t)k * 4);
        classes_[(size_t)k] = p.class_id;
        groups_[(size_t)k] = glabel[(size_t)p.class_id];
    }

    t0 = std::chrono::steady_clock::now();
    Tensor img = model.image_input(img_, prior_t, ctx_);
    out.boxes.clear();
    out.exported.clear();
    out.prompt_of.clear();
    out.iou_2d.clear();
    out.unsupported.clear();
    out.unlifted.clear();
    box_prompt_.clear();  // per_prompt: the prompt each exported box came from
    if (K > 0 && cfg.fusion_mode == FusionMode::per_prompt) {
        model.forward_per_prompt(img, plan_.cam_vec, plan_.plan, boxes_net_.data(), classes_.data(), K, ctx_,
                                 decoder_, kept_, nullptr, false, nullptr, &pass_);
        out.ms_network = ms_since(t0);
        t0 = std::chrono::steady_clock::now();
        for (const Pro3DPromptBox& kb : kept_) {
            out.boxes.push_back(kb.box);
            one_.assign(1, kb.box);
            export_boxes(one_, decoder_.config().class_names, cam, w_->label_export, one_exp_);
            if (one_exp_.empty()) continue;
            out.exported.push_back(one_exp_[0]);
            box_prompt_.push_back(kb.prompt);
        }
    } else if (K > 0) {
        model.forward(img, plan_.cam_vec, plan_.plan, boxes_net_.data(), classes_.data(), K, ctx_, heads_);
        out.ms_network = ms_since(t0);
        t0 = std::chrono::steady_clock::now();
        decoder_.decode(heads_.tasks, 0, out.boxes);
        export_boxes(out.boxes, decoder_.config().class_names, cam, w_->label_export, out.exported);
    }
    // the 2D <-> 3D link on the exported boxes
    one_.clear();
    for (const ExportedBox& e : out.exported) one_.push_back(e.ego);
    link_prompts(one_, orig_.data(), groups_.data(), K, cam.K, cam.lidar2cam, pc.src_w, pc.src_h, cfg.link_iou,
                 box_prompt_.empty() ? nullptr : box_prompt_.data(), link_);
    for (size_t i = 0; i < out.exported.size(); ++i) {
        const int p = box_prompt_.empty() ? link_.assign[i] : box_prompt_[i];
        out.prompt_of.push_back(p);
        out.unsupported.push_back(link_.assign[i] < 0 ? 1 : 0);
        out.iou_2d.push_back(link_.iou_2d[i]);
        if (p >= 0 && !out.unsupported.back()) {  // a linked prompt's (finer) class names the KITTI type
            const LabelExportConfig& ex = w_->label_export;
            auto it = ex.class_map.find(cfg.prompt_classes[(size_t)out.prompts[(size_t)p].class_id]);
            if (it != ex.class_map.end()) out.exported[i].type.assign(it->second);
        }
    }
    for (int k = 0; k < K; ++k)
        if (link_.unlifted[(size_t)k]) out.unlifted.push_back(k);
    out.ms_decode = ms_since(t0);
}

}  // namespace p3d
