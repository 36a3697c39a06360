// The public API over the model detectors (pro3d/models/*/detector.h). Every engine exception is
// translated to pro3d::Error here; nothing else crosses the header.
#include "pro3d/api/pro3d.h"

#include <atomic>
#include <chrono>
#include <optional>

#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "engine/parallel.h"
#include "layers/precision.h"
#include "pro3d/api/api_impl.h"
#include "pro3d/models/bev/detector.h"
#include "pro3d/models/dino/detector.h"
#include "pro3d/models/pro3d/detector.h"
#include "pro3d/models/pro3d/proj_prior.h"
#include "weights_io/tensor_file.h"

namespace pro3d {

// ---------------------------------------------------------------------------------------------
// Calibration

Calibration::Calibration() : impl_(std::make_unique<Impl>()) {}
Calibration::~Calibration() = default;
Calibration::Calibration(const Calibration& o) : impl_(std::make_unique<Impl>(*o.impl_)) {}
Calibration& Calibration::operator=(const Calibration& o) {
    *impl_ = *o.impl_;
    return *this;
}
Calibration::Calibration(Calibration&&) noexcept = default;
Calibration& Calibration::operator=(Calibration&&) noexcept = default;

Calibration Calibration::load(const std::string& spec, CalibFormat fmt) {
    return guarded([&] {
        Calibration c;
        c.impl_->cam = p3d::load_camera(spec, to_engine(fmt));
        return c;
    });
}

Calibration Calibration::from_matrices(const double K[9], const double l2c[16], const double* denorm) {
    return guarded([&] {
        p3d::Mat3 k;
        p3d::Mat4 t;
        std::copy(K, K + 9, k.begin());
        std::copy(l2c, l2c + 16, t.begin());
        std::array<double, 4> d{};
        if (denorm) std::copy(denorm, denorm + 4, d.begin());
        Calibration c;
        c.impl_->cam = p3d::make_camera(k, t, denorm ? &d : nullptr, "calibration matrices");
        return c;
    });
}

// ---------------------------------------------------------------------------------------------
// Detector

namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

p3d::WinoWeights wino_of(Winograd w) {
    switch (w) {
        case Winograd::stored: return p3d::WinoWeights::stored;
        case Winograd::off: return p3d::WinoWeights::none;
        default: return p3d::WinoWeights::per_call;
    }
}

}  // namespace

struct Model::Impl {
    ModelKind kind = ModelKind::bevheight;
    std::shared_ptr<const p3d::BevWeights> bev;
    std::shared_ptr<const p3d::Pro3DWeights> pro3d;
    std::shared_ptr<const p3d::dino::DinoWeights> dino;
};

struct Detector::Impl {
    ModelKind kind = ModelKind::bevheight;
    int threads = 0;                       // Options::threads (0: the calling thread's count)
    std::optional<p3d::BevDetector> bev;
    std::optional<p3d::dino::DinoDetector> dino;
    std::optional<p3d::Pro3DDetector> pro3d;
    std::optional<p3d::ProjPriorDetector> proj;
    cv::Mat prior_bgr_;
    std::vector<p3d::Prompt2D> prompts;
    p3d::Pro3DFrameResult p3d_r;
    std::atomic<bool> running{false};
    float thresh_2d = 0;
    cv::Mat bgr_;                          // RGB input converted (reused)
    p3d::CameraModel cam;                  // the frame's calibration (reused: no allocation)
    p3d::BevFrameResult bev_r;
    std::vector<p3d::dino::Detection2D> dets;
};

Detector::Detector(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Detector::Detector(Detector&&) noexcept = default;
Detector& Detector::operator=(Detector&&) noexcept = default;
Detector::~Detector() = default;

namespace {

void check_threads(const Options& opt) {
    if (opt.threads < 0) p3d::throw_input("Options::threads ", opt.threads, ": must be >= 0");
    if (opt.threads > 0) p3d::set_num_threads(opt.threads);
}

// The engine's per-thread setup (worker count, flush-to-zero of the thread and its OpenMP team),
// applied on the first run() from a thread and whenever the wanted count changes.
void thread_setup(int want) {
    thread_local int done = 0;
    const int n = want > 0 ? want : p3d::num_threads();
    if (done == n) return;
    p3d::set_num_threads(n);
    done = n;
}

}  // namespace

Model::Model() = default;

Model Model::load(const std::string& path, const Options& opt) {
    return guarded([&] {
        check_threads(opt);
        std::string graph;
        {
            p3d::TensorFile f = p3d::TensorFile::open(path);
            graph = f.meta("graph");
        }
        auto impl = std::make_shared<Impl>();
        const bool exact = opt.winograd == Winograd::off;
        const p3d::Precision prec = opt.precision == Precision::bf16   ? p3d::Precision::bf16
                                    : opt.precision == Precision::fp16 ? p3d::Precision::fp16
                                    : opt.precision == Precision::fp16fma ? p3d::Precision::fp16fma
                                                                       : p3d::Precision::fp32;
        p3d::check_precision(prec);  // before reading the weights: one line, Kind::unsupported
        if (!opt.detector2d.empty() && graph != "pro3d")
            p3d::throw_input(path, ": Options::detector2d is for Pro3D weights only");
        if (graph == "bevheight") {
            impl->kind = ModelKind::bevheight;
            impl->bev = p3d::BevWeights::load(path, to_engine(opt.label_format), exact, wino_of(opt.winograd), prec);
        } else if (graph == "pro3d") {
            impl->kind = ModelKind::pro3d;
            impl->pro3d = p3d::Pro3DWeights::load(path, to_engine(opt.label_format), exact, wino_of(opt.winograd),
                                                  opt.detector2d, prec);
        } else if (graph == "dino") {
            impl->kind = ModelKind::dino;
            impl->dino = p3d::dino::DinoWeights::load(path, wino_of(opt.winograd), exact, prec);
        } else {
            p3d::throw_input(path, ": metadata graph is '", graph, "'; this engine runs 'bevheight', 'pro3d' and 'dino' weights");
        }
        Model m;
        m.impl_ = std::move(impl);
        return m;
    });
}

ModelKind Model::kind() const {
    if (!impl_) throw Error(Error::Kind::bad_input, "pro3d::Model: empty (not loaded)");
    return impl_->kind;
}

Detector Detector::open(const Model& model, const Options& opt) {
    return guarded([&] {
        if (!model.impl_) p3d::throw_input("Detector::open: the Model is empty (not loaded)");
        check_threads(opt);
        const Model::Impl& w = *model.impl_;
        auto impl = std::make_unique<Impl>();
        impl->kind = w.kind;
        impl->threads = opt.threads;
        if (opt.drift_interval < 0)
            p3d::throw_input("Options::drift_interval ", opt.drift_interval, ": must be >= 0 (0 = never)");
        if (w.bev) {
            impl->bev.emplace(w.bev);
            impl->bev->drift_interval = opt.drift_interval;
        }
        if (w.pro3d) {
            impl->pro3d.emplace(w.pro3d);
            impl->pro3d->drift_interval = opt.drift_interval;
        }
        if (w.dino) impl->dino.emplace(w.dino);
        return Detector(std::move(impl));
    });
}

Detector Detector::open(const std::string& path, const Options& opt) {
    Options o = opt;
    Model m = Model::load(path, o);
    o.detector2d.clear();
    return open(m, o);
}

Detector Detector::open_baseline(Baseline b, const Options& opt) {
    return guarded([&] {
        check_threads(opt);
        if (!opt.detector2d.empty())
            p3d::throw_input(opt.detector2d, ": Options::detector2d is for Pro3D weights; the baseline needs prompts");
        auto impl = std::make_unique<Impl>();
        if (b != Baseline::proj_prior) p3d::throw_input("Detector::open_baseline: unknown baseline");
        impl->kind = ModelKind::proj_prior;
        impl->threads = opt.threads;
        p3d::ProjPriorConfig cfg;
        if (!opt.baseline_config.empty()) cfg = p3d::ProjPriorConfig::from_file(opt.baseline_config);
        impl->proj.emplace(cfg, to_engine(opt.label_format));
        return Detector(std::move(impl));
    });
}

ModelKind Detector::kind() const { return impl_->kind; }

int Detector::source_width() const {
    if (impl_->bev) return impl_->bev->preprocess_config().src_w;
    if (impl_->pro3d) return impl_->pro3d->preprocess_config().src_w;
    return 0;
}
int Detector::source_height() const {
    if (impl_->bev) return impl_->bev->preprocess_config().src_h;
    if (impl_->pro3d) return impl_->pro3d->preprocess_config().src_h;
    return 0;
}

std::vector<std::string> Detector::class_names_2d() const {
    std::vector<std::string> out;
    if (impl_->dino)
        for (int c = 0; c < impl_->dino->config().num_classes; ++c) out.push_back(impl_->dino->config().class_name(c));
    if (impl_->pro3d) out = impl_->pro3d->config().prompt_classes;
    if (impl_->proj) out = impl_->proj->prompt_classes();
    return out;
}

void Detector::set_score_threshold_2d(float t) {
    guarded([&] {
        if (!(t >= 0 && t <= 1)) p3d::throw_input("2D score threshold ", t, ": must be a number in [0, 1]");
        impl_->thresh_2d = t;
        if (impl_->pro3d) impl_->pro3d->score_threshold_2d = t;
        return 0;
    });
}

namespace {
p3d::Ctx& ctx_of(Detector::Impl& m) {
    static thread_local p3d::Ctx none;  // the baseline runs no network: an empty profile
    return m.bev ? m.bev->ctx() : m.pro3d ? m.pro3d->ctx() : m.dino ? m.dino->ctx() : none;
}
}  // namespace

std::vector<Box2D> Detector::read_prompts(const std::string& path, int img_w, int img_h) const {
    return guarded([&] {
        if (!impl_->pro3d && !impl_->proj) p3d::throw_input(path, ": prompts need Pro3D weights (graph 'pro3d') or a baseline");
        const std::vector<std::string>& classes =
            impl_->pro3d ? impl_->pro3d->config().prompt_classes : impl_->proj->prompt_classes();
        std::vector<Box2D> out;
        for (const p3d::Prompt2D& p : p3d::read_prompts_json(path, classes, img_w, img_h))
            out.push_back({p.x0, p.y0, p.x1, p.y1, p.class_id, p.score});
        return out;
    });
}

void Detector::set_profile(bool on) { ctx_of(*impl_).prof.enabled = on; }
std::string Detector::profile_table() const { return ctx_of(*impl_).prof.table(); }

void Detector::run(const Frame& frame, Result& out) {
    bool expected = false;
    if (!impl_->running.compare_exchange_strong(expected, true))
        throw Error(Error::Kind::busy, "pro3d::Detector::run: instance already running on another thread");
    struct Release {
        std::atomic<bool>& r;
        ~Release() { r.store(false); }
    } release{impl_->running};
    guarded([&] {
        Impl& m = *impl_;
        thread_setup(m.threads);
        const cv::Mat bgr = as_bgr(frame.image, m.bgr_, frame.name);
        size_t nb = 0;  // boxes written: Result::boxes' elements (and their label strings) are reused
        auto next_box = [&]() -> Box3D& {
            if (nb == out.boxes.size()) out.boxes.emplace_back();
            return out.boxes[nb++];
        };
        struct Trim {  // also on an exception: no stale boxes
            std::vector<Box3D>& v;
            const size_t& n;
            ~Trim() { v.resize(n); }
        } trim{out.boxes, nb};
        out.detections2d.clear();
        out.unlifted.clear();
        out.timing = Timing{};
        out.prompted = false;
        out.num_decoded = 0;
        out.drift_px = -1;
        out.drift_warning = false;
        if (m.bev) {
            if (!frame.calib) p3d::throw_input(frame.name, ": a 3D model needs the camera calibration");
            if (frame.prompts) p3d::throw_input(frame.name, ": a BEVHeight model takes no prompts");
            p3d::CameraModel& cam = m.cam;
            cam = frame.calib->impl().cam;
            cam.img_w = m.bev->preprocess_config().src_w;  // 2D boxes are clipped to the source image
            cam.img_h = m.bev->preprocess_config().src_h;
            const cv::Mat* prior = nullptr;
            cv::Mat prior_view;
            if (frame.prior) {
                prior_view = as_bgr(*frame.prior, m.prior_bgr_, frame.prior_name);
                prior = &prior_view;
            }
            m.bev->run(bgr, prior, cam, m.bev_r, frame.name, frame.prior_name);
            out.num_decoded = (int)m.bev_r.boxes.size();
            for (const p3d::ExportedBox& e : m.bev_r.exported) to_api(e, next_box());
            out.timing.preprocess_ms = m.bev_r.ms_preprocess;
            out.timing.network_ms = m.bev_r.ms_network;
            out.timing.decode_ms = m.bev_r.ms_decode + m.bev_r.ms_plan;
            out.drift_px = m.bev_r.drift.px;
            out.drift_warning = m.bev_r.drift.warning;
        } else if (m.pro3d || m.proj) {
            if (!frame.calib) p3d::throw_input(frame.name, ": a 3D model needs the camera calibration");
            p3d::CameraModel& cam = m.cam;
            cam = frame.calib->impl().cam;
            if (frame.prompts) {
                m.prompts.clear();
                for (const Box2D& b : *frame.prompts) m.prompts.push_back({b.x0, b.y0, b.x1, b.y1, b.class_id, b.score});
            }
            p3d::Pro3DFrameResult& r = m.p3d_r;
            if (m.proj) {
                if (!frame.prompts) p3d::throw_input(frame.name, ": the proj-prior baseline needs 2D prompts (--prompts)");
                if (frame.prior) p3d::throw_input(frame.name, ": the proj-prior baseline takes no scene prior");
                m.proj->run(cam, m.prompts, bgr.cols, bgr.rows, r, frame.name);
            } else {
                cam.img_w = m.pro3d->preprocess_config().src_w;
                cam.img_h = m.pro3d->preprocess_config().src_h;
                const cv::Mat* prior = nullptr;
                cv::Mat prior_view;
                if (frame.prior) {
                    prior_view = as_bgr(*frame.prior, m.prior_bgr_, frame.prior_name);
                    prior = &prior_view;
                }
                m.pro3d->run(bgr, prior, cam, frame.prompts ? &m.prompts : nullptr, r, frame.name, frame.prior_name);
            }
            out.prompted = true;
            out.num_decoded = (int)r.boxes.size();
            for (size_t i = 0; i < r.exported.size(); ++i) {
                Box3D& b = next_box();
                to_api(r.exported[i], b);
                b.prompt = r.prompt_of[i];
                b.iou_2d = (float)r.iou_2d[i];
                b.unsupported = r.unsupported[i] != 0;
            }
            for (const p3d::Prompt2D& p : r.prompts) out.detections2d.push_back({p.x0, p.y0, p.x1, p.y1, p.class_id, p.score});
            out.unlifted = r.unlifted;
            out.drift_px = r.drift.px;
            out.drift_warning = r.drift.warning;
            out.timing.preprocess_ms = r.ms_preprocess;
            out.timing.detect2d_ms = r.ms_detect2d;
            out.timing.network_ms = r.ms_network;
            out.timing.decode_ms = r.ms_decode;
        } else if (m.dino) {
            auto t0 = std::chrono::steady_clock::now();
            m.dino->run(bgr, m.thresh_2d, m.dets, frame.name);
            out.timing.detect2d_ms = ms_since(t0);
            for (const auto& d : m.dets) out.detections2d.push_back({d.x0, d.y0, d.x1, d.y1, d.class_id, d.score});
        }
        return 0;
    });
}

const char* version() { return PRO3D_VERSION_STRING; }

}  // namespace pro3d
