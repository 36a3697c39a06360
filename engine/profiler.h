#pragma once
// Per-stage wall-clock timers. A stage is timed with `auto t = ctx.prof.scope("backbone");`.
// Off by default (a scope then costs one branch). Names must be string literals (not copied).
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace p3d {

class Profiler {
  public:
    struct Entry {
        const char* name;
        double total_ms = 0;
        int64_t calls = 0;
    };
    class Scope {
      public:
        Scope(Profiler* p, const char* name) : p_(p), name_(name) {
            if (p_) t0_ = std::chrono::steady_clock::now();
        }
        ~Scope() {
            if (p_) p_->add(name_, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0_).count());
        }
        Scope(const Scope&) = delete;
        Scope& operator=(const Scope&) = delete;

      private:
        Profiler* p_;
        const char* name_;
        std::chrono::steady_clock::time_point t0_;
    };
    bool enabled = false;
    Scope scope(const char* name) { return Scope(enabled ? this : nullptr, name); }
    void add(const char* name, double ms);
    void reset() { entries_.clear(); }
    const std::vector<Entry>& entries() const { return entries_; }
    std::string table() const;

  private:
    std::vector<Entry> entries_;
};

}  // namespace p3d
