#pragma once
// The `fovea` decoder's two octree loops (fovea_decoder.cpp), on their own so that every form of
// them is tested on any machine (tests/common/codec/octree_kernels_test.cpp): the dispatching
// count_children() and expand() pick the widest form the CPU has once, so a test machine with
// AVX2 would otherwise never run the SSE2 or portable ones.
//
// A node's grid coordinates at its depth are packed x | y << 21 | z << 42: a child's are the
// parent's shifted left by one (every field at once) plus its child-index bits.
#include <cstddef>
#include <cstdint>

namespace fovea::codec::detail {

constexpr std::uint64_t kFieldMask = (1u << 21) - 1;  ///< one packed coordinate

struct ChildTable {
  alignas(64) std::uint64_t bits[256][8];  ///< the occupied children's offsets, in child-index order
  std::uint8_t count[256];
  ChildTable();
};
const ChildTable& child_table();

/// The children of n occupancy bytes (their popcounts' sum); `empty` is set when a byte is 0.
std::uint64_t count_children(const std::uint8_t* occ, std::size_t n, bool& empty);
/// The children of n_nodes nodes, in order, from their occupancy bytes: all eight slots of a node
/// are written (its row of ChildTable::bits or'ed with its shifted coordinates) and the pointer
/// moves by the children present, so `nx` needs room for the children plus 7 slots.
void expand(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
            const ChildTable& ct);

/// The forms the dispatchers choose from (x86-64: the AVX2 and popcnt ones only when the CPU has
/// them; have_avx2() / have_popcnt() say so).
std::uint64_t count_children_portable(const std::uint8_t* occ, std::size_t n, bool& empty);
void expand_portable(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
                     const ChildTable& ct);
#if defined(__x86_64__)
bool have_avx2();
bool have_popcnt();
std::uint64_t count_children_popcnt(const std::uint8_t* occ, std::size_t n, bool& empty);
void expand_sse2(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
                 const ChildTable& ct);
void expand_avx2(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
                 const ChildTable& ct);
#endif

}  // namespace fovea::codec::detail
