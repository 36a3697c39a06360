#include "weights_io/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "engine/check.h"

namespace p3d {

namespace {

// write(2) until done; false on error (errno set).
bool write_all(int fd, const char* p, size_t n) {
    while (n > 0) {
        ssize_t w = ::write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            return false;
        }
        p += w;
        n -= (size_t)w;
    }
    return true;
}

}  // namespace

void write_file_atomic(const std::string& path, const void* data, size_t size, const char* failure) {
    namespace fs = std::filesystem;
    const fs::path target(path);
    const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
    const std::string tmp = (dir / ("." + target.filename().string() + ".tmp." + std::to_string(::getpid()))).string();
    int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) throw_input(path, ": ", failure, " (", std::strerror(errno), ")");
    const bool ok = write_all(fd, static_cast<const char*>(data), size) && ::fsync(fd) == 0;
    const int err = errno;
    if (::close(fd) != 0 || !ok) {
        ::unlink(tmp.c_str());
        throw_input(path, ": ", failure, " (write: ", std::strerror(ok ? errno : err), ")");
    }
    if (::rename(tmp.c_str(), path.c_str()) != 0) {
        const int e = errno;
        ::unlink(tmp.c_str());
        throw_input(path, ": ", failure, " (rename into place: ", std::strerror(e), ")");
    }
    // The rename itself reaches the disk only with the folder's entry: fsync the folder.
    int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        ::fsync(dfd);  // advisory: some file systems refuse fsync on a folder
        ::close(dfd);
    }
}

}  // namespace p3d
