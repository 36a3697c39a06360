#pragma once
// The public C++ API of the Pro3D engine: the one header an integrator includes.
// Standard library only; every engine type stays behind the pimpl.
//
//   pro3d::Detector det = pro3d::Detector::open("model.safetensors", {.threads = 2});
//   pro3d::Calibration cal = pro3d::Calibration::load("cam.json,l2c.json", pro3d::CalibFormat::dair);
//   pro3d::Frame f{.image = {pixels, 1920, 1080, 1920 * 3, pro3d::PixelFormat::bgr}, .calib = &cal};
//   pro3d::Result r;
//   det.run(f, r);              // r.boxes: 3D boxes; r.detections2d: 2D boxes (2D models, prompts)
//
// N instances over one copy of the weights, one per thread:
//   pro3d::Model model = pro3d::Model::load("model.safetensors");
//   pro3d::Detector a = pro3d::Detector::open(model), b = pro3d::Detector::open(model);
//
// Thread safety:
// * One Detector is used by one thread at a time. A second thread calling run() on an instance
//   that is already running throws Error{Kind::busy}; it never races.
// * Separate Detector instances are independent (each has its own activation pool, plan and
//   scratch; opened from a path it also owns its weights, opened from a Model it shares the
//   Model's read-only weights) and may run concurrently on separate threads.
// * Options::threads sets the engine's worker count (OpenMP) of the thread that calls run():
//   run() applies it (or, when 0, the calling thread's current count) on its first call from a
//   thread, together with the flush-to-zero mode the engine runs in, so every thread computes
//   the same results.
// * Results are bit-identical for any thread count and on any thread.
// Memory: after the first frame of a given size (and prompt count), run() makes no heap
// allocation when the same Result is passed again (its vectors and strings are reused). One
// exception: a frame with a scene prior (Pro3D, BEVHeight with use_prior) that measures the
// camera drift (every frame by default, Options::drift_interval) does so with OpenCV's phase
// correlation, which allocates.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "pro3d/api/version.h"

namespace pro3d {

// Every failure the API reports. bad_input: a file, value or frame the caller handed in is
// wrong (the message names it); busy: concurrent run() on one instance; unsupported: this CPU or
// build lacks an instruction-set feature a requested option needs (Precision::bf16 without
// AVX512-BF16, Precision::fp16fma outside armv8.2 builds; the CLI exits 4); internal: a broken engine invariant (a bug: please report it).
class Error : public std::runtime_error {
  public:
    enum class Kind { bad_input, busy, internal, unsupported };
    Error(Kind k, const std::string& what) : std::runtime_error(what), kind_(k) {}
    Kind kind() const { return kind_; }

  private:
    Kind kind_;
};

enum class Winograd { per_call, stored, off };  // off = direct summation order ("exact")
// Arithmetic of the GEMM layers (Linear; convolutions on the direct GEMM path), chosen at
// Model::load (docs/precision.md). fp32: the default and the reference of record. bf16:
// weights and activations rounded to bfloat16, products summed in fp32 (AVX512-BF16 only:
// Model::load throws Error::Kind::unsupported elsewhere). fp16: weights stored as fp16 (half the
// bytes), arithmetic fp32; any CPU. fp16fma: Linear + GEMM convs in fp16 arithmetic (fp16
// operands, fp16 chunk sums of 16 products added in fp32; Winograd fp32), armv8.2 builds only
// (Error::Kind::unsupported elsewhere). Norms, softmax, sampling and deformable convs stay fp32.
enum class Precision { fp32, bf16, fp16, fp16fma };
enum class CalibFormat { dair, kitti, rope3d };
enum class PixelFormat { bgr, rgb };            // 8-bit, 3 interleaved channels
enum class ModelKind { bevheight, dino, pro3d, proj_prior };
// Weights-free 3D models (Detector::open_baseline). proj_prior: the paper's "proj. w/ class
// prior" (Table 1): each prompt's bottom-centre ray meets the ground plane, the box takes its
// class's size and yaw prior (docs/pro3d.md "Baseline: proj. w/ class prior").
enum class Baseline { proj_prior };

struct Options {
    int threads = 0;                      // 0: keep the process setting
    Winograd winograd = Winograd::per_call;
    Precision precision = Precision::fp32;  // read by Model::load
    CalibFormat label_format = CalibFormat::dair;  // KITTI class map of the label output
    std::string detector2d;               // Pro3D: DINO weights for its own prompts (optional)
    // Baselines: a JSON file of the baseline's config keys (proj_prior: "prior" {class: {w, l,
    // h, yaw}}, "yaw_prior", "max_range", "score_threshold"); empty = the defaults.
    std::string baseline_config;
    // A model with a scene prior (Pro3D, BEVHeight with use_prior): measure the camera drift on
    // every drift_interval-th frame (the
    // first included; Result::drift_px = -1 on the others); 0 = never. Frames that measure it
    // allocate (OpenCV's phase correlation); the others make no heap allocation.
    int drift_interval = 1;
};

// A camera's calibration: intrinsics, ego (virtual LiDAR) -> camera, ground plane.
class Calibration {
  public:
    // spec as `pro3d detect --calib`: dair "INTR.json[,L2C.json]", kitti/rope3d "CALIB.txt[,DENORM.txt]".
    static Calibration load(const std::string& spec, CalibFormat fmt);
    // K row-major 3x3 (original image pixels), lidar_to_cam row-major 4x4; denorm (a, b, c, d)
    // camera-frame ground plane with (a, b, c) up, or null for "ego plane z = 0".
    static Calibration from_matrices(const double K[9], const double lidar_to_cam[16], const double* denorm = nullptr);
    Calibration();
    ~Calibration();
    Calibration(const Calibration&);
    Calibration& operator=(const Calibration&);
    Calibration(Calibration&&) noexcept;
    Calibration& operator=(Calibration&&) noexcept;

    struct Impl;
    const Impl& impl() const { return *impl_; }

  private:
    std::unique_ptr<Impl> impl_;
};

struct Image {
    const std::uint8_t* data = nullptr;
    int width = 0, height = 0;
    std::size_t stride = 0;               // bytes per row (>= 3 * width)
    PixelFormat format = PixelFormat::bgr;
};

// A 2D box: a prompt handed in, or a 2D detection out. Pixels of the original image.
struct Box2D {
    float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    int class_id = 0;                     // index into Detector::class_names_2d()
    float score = 1;
};

struct Frame {
    Image image;
    const Calibration* calib = nullptr;   // required by 3D models
    const Image* prior = nullptr;         // the camera's scene prior (Pro3D / BEVHeight models trained with one, use_prior)
    const std::vector<Box2D>* prompts = nullptr;  // Pro3D: external 2D boxes instead of its own detector
    std::string name = "frame";           // names the frame in error messages
    std::string prior_name = "scene prior";  // names the prior in error messages
};

// A 3D box. Ego frame (virtual LiDAR): bottom centre x, y, z (m), w (across yaw), l (along
// yaw), h, yaw (rad). `camera`: the KITTI label values (camera frame, physical sizes) and the
// box's projection clipped to the image.
struct Box3D {
    float x = 0, y = 0, z = 0, w = 0, l = 0, h = 0, yaw = 0;
    int class_index = 0;                  // the model's 3D class (head label)
    std::string label;                    // KITTI type written to label files
    float score = 0;
    struct Camera {
        double x = 0, y = 0, z = 0, h = 0, w = 0, l = 0, ry = 0, alpha = 0;
        double box2d[4] = {0, 0, 0, 0};   // x1, y1, x2, y2
    } camera;
    int prompt = -1;                      // Pro3D: index of the 2D box it came from, -1 none
    float iou_2d = 0;                     // IoU of the projection with that 2D box
    bool unsupported = false;             // Pro3D: no prompt matches its projection
};

struct Timing {
    double preprocess_ms = 0, detect2d_ms = 0, network_ms = 0, decode_ms = 0;
};

struct Result {
    std::vector<Box3D> boxes;             // after the model's score cut, descending score
    std::vector<Box2D> detections2d;      // 2D models; Pro3D: the prompts used
    std::vector<int> unlifted;            // Pro3D: prompts that produced no 3D box
    int num_decoded = 0;                  // 3D boxes before the score cut
    bool prompted = false;                // a Pro3D result: boxes carry their prompt link
    // A model with a prior (Pro3D, BEVHeight with use_prior): camera drift against it in
    // full-resolution pixels (-1: not measured,
    // +inf: alignment failed); drift_warning when it exceeds 2 px with a reliable alignment
    // (docs/pro3d.md "Scene prior"): the prior and the calibration may no longer hold.
    double drift_px = -1;
    bool drift_warning = false;
    Timing timing;
    std::string kitti_labels() const;     // one KITTI line per 3D box (BEVHeight's result2kitti)
    // The JSON `pro3d detect` writes (docs/bevheight-io.md); `extra` string fields are added
    // at the top level (e.g. image, calib).
    std::string json(const std::vector<std::pair<std::string, std::string>>& extra = {}) const;
};

class Detector;

// A loaded weights file: the packed weights, immutable after load, shared by every Detector
// opened from it (copies of a Model share the same weights; they are freed with the last Model
// or Detector that uses them). Safe to use from several threads.
class Model {
  public:
    // Reads and packs a weights file written by reference/export.py, as Detector::open(path,
    // opt) does: reads opt.winograd, opt.label_format and opt.detector2d (a Pro3D model's 2D
    // detector is loaded once and shared as well); opt.threads as Detector::open. Throws
    // Error{bad_input} naming the file on anything wrong with it.
    static Model load(const std::string& weights_path, const Options& opt = {});
    Model();                              // empty: Detector::open refuses it
    ModelKind kind() const;               // Error{bad_input} for an empty Model
    bool empty() const { return !impl_; }

    struct Impl;

  private:
    friend class Detector;
    std::shared_ptr<const Impl> impl_;
};

class Detector {
  public:
    // Opens a weights file written by reference/export.py; throws Error{bad_input} naming the
    // file on anything wrong with it.
    static Detector open(const std::string& weights_path, const Options& opt = {});
    // An instance over a loaded Model's shared weights, with its own activation pool and scratch.
    // Reads only opt.threads (the weight options are the Model's); Error{bad_input} for an empty
    // Model.
    static Detector open(const Model& model, const Options& opt = {});
    // A weights-free baseline (kind() = ModelKind::proj_prior). It needs Frame::calib and
    // Frame::prompts (no 2D detector: Options::detector2d is an error), takes no prior, and
    // accepts any image size (the frame's size is the source size: prompts are clipped to it);
    // source_width/height() are 0. Its Result is a Pro3D result (prompted, prompt links; every
    // box is its own prompt's, as Pro3D's per-prompt mode; boxes in prompt order; a prompt whose
    // ray misses the ground is in Result::unlifted). Error{bad_input} for a bad baseline_config.
    static Detector open_baseline(Baseline b, const Options& opt = {});
    Detector(Detector&&) noexcept;
    Detector& operator=(Detector&&) noexcept;
    ~Detector();

    ModelKind kind() const;
    int source_width() const;             // image size the model expects (3D models)
    int source_height() const;
    std::vector<std::string> class_names_2d() const;  // 2D / prompt classes (empty for BEVHeight)
    void set_score_threshold_2d(float t); // 2D detections kept (dino; Pro3D's own prompts)
    // Pro3D: reads a prompts JSON file (docs/pro3d.md "Prompts") against this model's prompt
    // classes, validated and clipped to an image of img_w x img_h; Error{bad_input} naming the file.
    std::vector<Box2D> read_prompts(const std::string& json_path, int img_w, int img_h) const;
    void set_profile(bool on);            // per-stage timing (off by default)
    std::string profile_table() const;    // the stages' times so far, one line each

    // Runs one frame. Throws Error{bad_input} for a bad frame (size, missing calibration or
    // prior, bad prompts), Error{busy} on concurrent use.
    void run(const Frame& frame, Result& out);

    struct Impl;

  private:
    explicit Detector(std::unique_ptr<Impl> impl);
    std::unique_ptr<Impl> impl_;
};

const char* version();  // PRO3D_VERSION_STRING

}  // namespace pro3d
