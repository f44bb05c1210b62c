// Writes a seed corpus for fovea_decode_fuzz: real `fovea` payloads of small clouds with varied
// settings, and `parts` payloads of several of them, in the fuzzer's input format (u8 options,
// u32 point count, payload).
//   fovea_fuzz_seeds DIR
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "fovea/common/codec/codec.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fovea_fuzz_seeds DIR\n");
    return 2;
  }
  using Params = std::vector<std::pair<std::string, std::string>>;
  const Params settings[] = {{},
                             {{"color_bits", "4"}, {"step_m", "0.01"}},
                             {{"merge", "true"}, {"step_m", "0.05"}},
                             {{"merge", "true"}, {"merge_refine_bits", "2"}, {"step_m", "0.02"}},
                             {{"entropy", "zstd"}},
                             {{"entropy", "stored"}},
                             {{"chunk_points", "1024"}, {"step_m", "0.002"}}};
  std::mt19937 rng(7);
  int k = 0;
  for (const Params& p : settings)
    for (std::size_t n : {1u, 5u, 60u, 700u, 3000u}) {
      fovea::Cloud cloud(n);
      std::uniform_real_distribution<float> u(-1, 1);
      for (auto& pt : cloud) {
        pt = {u(rng), u(rng), u(rng) + 2, std::uint8_t(rng()), std::uint8_t(rng()), std::uint8_t(rng())};
        if (rng() % 4 == 0 && &pt != &cloud[0]) pt = *(&pt - 1);  // some duplicates
      }
      const auto codec = fovea::codec::make_codec(fovea::CodecSpec{"fovea", p}, "seeds");
      auto bytes = fovea::codec::encode(*codec, cloud);
      std::uint32_t count = static_cast<std::uint32_t>(n);
      std::uint8_t options = static_cast<std::uint8_t>(k & 1);
      if (k % 3 == 2) {  // a parts payload: this cloud in two pieces and a raw piece of one point
        const auto half = static_cast<std::ptrdiff_t>(n / 2);
        const auto raw = fovea::codec::make_codec(fovea::CodecSpec{"raw", {}}, "seeds");
        const auto a = fovea::codec::encode(*codec, std::span(cloud).first(static_cast<std::size_t>(half)));
        const auto b = fovea::codec::encode(*codec, std::span(cloud).subspan(static_cast<std::size_t>(half)));
        const auto c = fovea::codec::encode(*raw, std::span(cloud).first(1));
        const std::span<const std::uint8_t> pieces[] = {a, b, c};
        bytes = fovea::codec::encode_parts(pieces);
        count += 1;
        options |= 2;
      }
      const std::string path = std::string(argv[1]) + "/seed_" + std::to_string(k++);
      FILE* f = std::fopen(path.c_str(), "wb");
      if (!f) {
        std::perror(path.c_str());
        return 1;
      }
      std::fwrite(&options, 1, 1, f);
      std::fwrite(&count, 4, 1, f);  // little-endian host
      std::fwrite(bytes.data() + fovea::codec::kEnvelopeSize, 1, bytes.size() - fovea::codec::kEnvelopeSize, f);
      std::fclose(f);
    }
  std::printf("fovea_fuzz_seeds: %d seeds in %s\n", k, argv[1]);
  return 0;
}
