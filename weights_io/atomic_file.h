#pragma once
// Durable output files: the bytes go to a temporary file in the target's folder
// (".NAME.tmp.PID"), which is fsync'd and renamed over NAME, then the folder is fsync'd. A reader
// (or a restarted run) sees the old file or the complete new one, never a prefix, even if the
// process is killed or the machine loses power mid-write. Throws InputError
// "<path>: <failure> (<reason>)"; `failure` lets a caller keep its own wording.
#include <cstddef>
#include <string>
#include <string_view>

namespace p3d {

void write_file_atomic(const std::string& path, const void* data, size_t size,
                       const char* failure = "cannot create file");
inline void write_file_atomic(const std::string& path, std::string_view bytes,
                              const char* failure = "cannot create file") {
    write_file_atomic(path, bytes.data(), bytes.size(), failure);
}

}  // namespace p3d
