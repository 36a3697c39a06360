#pragma once
// Input limits of the readers (docs/reliability.md, "Limits"). Each reader checks the size it is
// about to allocate from (file bytes, image header dimensions, entry counts) against these before
// allocating, and fails with InputError "<file>: <problem>" (exit status 2 from the CLI). The
// weights-file limits live with the reader (weights_io/tensor_file.h), the prompt count in
// pro3d/models/pro3d/prompts.h (kMaxPrompts).
#include <cstdint>

namespace p3d {

// JSON (calibration, labels, prompts, split, baseline config), KITTI/Rope3D calibration and
// ground-plane text, KITTI label text: the whole file is read into memory.
constexpr uint64_t kMaxTextFileBytes = 16ull << 20;  // 16 MiB
// `pro3d detect --list`: the list file and its number of frames (every frame's calibration is
// read up front).
constexpr uint64_t kMaxListFileBytes = 32ull << 20;  // 32 MiB
constexpr int kMaxListFrames = 100000;
// Images: the encoded file, and the decoded size read from the header before decoding.
constexpr uint64_t kMaxImageFileBytes = 256ull << 20;  // 256 MiB
constexpr int kMaxImageSide = 16384;                   // width and height, pixels
constexpr int64_t kMaxImagePixels = 1ll << 26;         // 64 Mi pixels (8192 x 8192; 192 MiB as BGR)

}  // namespace p3d
