#pragma once
// Error policy (docs/architecture.md): bad user input (files, configs, flags) throws InputError,
// whose message names the file and the problem; the CLI prints it on one line and exits 2.
// Broken layer contracts (shape mismatch between layers) throw ShapeError via P3D_CHECK, which
// stays on in Release. Inner kernels only use assert().
#include <sstream>
#include <stdexcept>
#include <string>

namespace p3d {

struct Error : std::runtime_error {
    using std::runtime_error::runtime_error;
};
// A user-supplied file, config value or flag is malformed. Exit status 2 in the CLI.
struct InputError : Error {
    using Error::Error;
};
// The CPU or the build lacks an instruction-set feature a requested option needs (e.g.
// --precision bf16 without AVX512-BF16). Exit status 4 in the CLI, as the start-up CPU check.
struct UnsupportedError : Error {
    using Error::Error;
};
// An internal contract between layers was broken (a bug, or a config the model cannot run).
struct ShapeError : Error {
    using Error::Error;
};

namespace detail {
template <class... A>
std::string cat(const A&... a) {
    std::ostringstream os;
    (os << ... << a);
    return os.str();
}
}  // namespace detail

template <class... A>
[[noreturn]] void throw_input(const A&... a) {
    throw InputError(detail::cat(a...));
}

}  // namespace p3d

#define P3D_CHECK(cond, ...)                                                                   \
    do {                                                                                       \
        if (!(cond))                                                                           \
            throw ::p3d::ShapeError(::p3d::detail::cat(__FILE__, ":", __LINE__, ": check '",   \
                                                       #cond, "' failed: ", ##__VA_ARGS__));   \
    } while (0)
