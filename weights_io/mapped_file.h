#pragma once
// Read-only memory map of a whole file (RAII). Throws InputError naming the file.
// The descriptor stays open until release(), so changed_since_open() can tell whether the file
// was written in place (size or mtime of the same inode moved) while it was being read.
#include <cstddef>
#include <cstdint>
#include <string>

namespace p3d {

class MappedFile {
  public:
    explicit MappedFile(const std::string& path);
    ~MappedFile();
    MappedFile(const MappedFile&) = delete;
    MappedFile& operator=(const MappedFile&) = delete;
    const uint8_t* data() const { return data_; }
    size_t size() const { return size_; }
    const std::string& path() const { return path_; }
    // True if the opened inode's size or mtime differ from what they were at open (an
    // in-place overwrite or truncation). A rename over the path does not touch the opened inode.
    bool changed_since_open() const;
    // Unmaps and closes; data() is null afterwards.
    void release();

  private:
    std::string path_;
    const uint8_t* data_ = nullptr;
    size_t size_ = 0;
    int fd_ = -1;
    long long mtime_ns_ = 0;
};

}  // namespace p3d
