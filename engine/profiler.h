#pragma once
// Per-stage wall-clock timers. A stage is timed with `auto t = ctx.prof.scope("backbone");`.
// Off by default (a scope then costs one branch). Names must be string literals (not copied).
#include <chrono>
#include <cstdint>
#include <deque>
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
    // Per-shape conv stages ("conv.winograd 256>256 k3 s1 d1 g1 54x96"; layers/conv.cpp): a
    // diagnostic of the benches' --conv-shapes, whose names intern() keeps (it allocates).
    bool conv_shapes = false;
    Scope scope(const char* name) { return Scope(enabled ? this : nullptr, name); }
    // A stable copy of `name` for scope(): the same pointer for the same text.
    const char* intern(const std::string& name);
    void add(const char* name, double ms);
    void reset() { entries_.clear(); }
    const std::vector<Entry>& entries() const { return entries_; }
    std::string table() const;

  private:
    std::vector<Entry> entries_;
    std::deque<std::string> names_;  // intern()'s copies (a deque never moves them)
};

}  // namespace p3d
