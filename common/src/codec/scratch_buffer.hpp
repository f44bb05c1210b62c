#pragma once
// Scratch arrays of the codecs: memory kept between uses (a frame loop allocates nothing per frame)
// and never initialized.
// Owns: ScratchBuffer. Thread-safety: one owner thread at a time (the codecs keep them per thread
// or per chunk).
#include <algorithm>
#include <cstddef>
#include <memory>
#include <span>

namespace fovea::codec::detail {

/// Scratch array that keeps its memory between uses and never initializes it (unlike
/// std::vector::resize): resize() returns storage for n elements whose contents are unspecified.
template <class T>
class ScratchBuffer {
 public:
  T* resize(std::size_t n) {
    if (n > cap_) {
      const std::size_t cap = std::max(n, cap_ + cap_ / 2);
      p_.reset(new T[cap]);
      cap_ = cap;
    }
    n_ = n;
    return p_.get();
  }
  /// Shrinks the logical size (the memory stays).
  void truncate(std::size_t n) { n_ = n < n_ ? n : n_; }
  T* data() { return p_.get(); }
  const T* data() const { return p_.get(); }
  std::size_t size() const { return n_; }
  T& operator[](std::size_t i) { return p_[i]; }
  const T& operator[](std::size_t i) const { return p_[i]; }
  std::span<T> span() { return {p_.get(), n_}; }
  std::span<const T> span() const { return {p_.get(), n_}; }
  T* begin() { return p_.get(); }
  T* end() { return p_.get() + n_; }
  const T* begin() const { return p_.get(); }
  const T* end() const { return p_.get() + n_; }

 private:
  std::unique_ptr<T[]> p_;
  std::size_t cap_ = 0, n_ = 0;
};

}  // namespace fovea::codec::detail
