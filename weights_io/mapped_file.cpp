#include "weights_io/mapped_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "engine/check.h"

namespace p3d {

namespace {

long long ns_of(const struct timespec& t) { return (long long)t.tv_sec * 1000000000LL + t.tv_nsec; }

}  // namespace

MappedFile::MappedFile(const std::string& path) : path_(path) {
    int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw_input(path, ": cannot open: ", std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        ::close(fd);
        throw_input(path, ": not a regular file");
    }
    size_ = (size_t)st.st_size;
    mtime_ns_ = ns_of(st.st_mtim);
    if (size_ > 0) {
        void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
        if (p == MAP_FAILED) {
            ::close(fd);
            throw_input(path, ": mmap failed: ", std::strerror(errno));
        }
        data_ = static_cast<const uint8_t*>(p);
    }
    fd_ = fd;
}

bool MappedFile::changed_since_open() const {
    if (fd_ < 0) return false;
    struct stat st {};
    if (::fstat(fd_, &st) != 0) return true;
    // not ctime: a rename over the path unlinks the opened inode, which moves its ctime
    return (size_t)st.st_size != size_ || ns_of(st.st_mtim) != mtime_ns_;
}

void MappedFile::release() {
    if (data_) ::munmap(const_cast<uint8_t*>(data_), size_);
    data_ = nullptr;
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
}

MappedFile::~MappedFile() { release(); }

}  // namespace p3d
