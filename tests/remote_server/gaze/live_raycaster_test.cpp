// LiveRaycaster: hand-computed geometry through inserts, moves, removals and re-inserts of keys;
// agreement with a from-scratch GazeRaycaster build of the same disc set on random rays; immutable
// views; casts from other threads while commits go on. Map frame, metres.
#include "fovea/server/gaze/live_raycaster.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>
#include <unordered_map>
#include <vector>

namespace fovea::server {
namespace {

constexpr double kTol = 1e-4;  // metres

/// Disc of radius 0.1 m at (x, y, z) facing −z (towards an eye below it).
Disc facing_down(float x, float y, float z, float r = 0.1f) { return {{x, y, z}, {0, 0, -1}, r}; }

DiscChanges upsert(std::uint64_t key, const Disc& d) {
  DiscChanges c;
  c.upserted.push_back({key, d});
  return c;
}
DiscChanges remove(std::uint64_t key) {
  DiscChanges c;
  c.removed.push_back(key);
  return c;
}

const Eigen::Vector3d kUp(0, 0, 1);

TEST(LiveRaycaster, InsertedDiscIsHitAtExactDistanceWithItsKey) {
  LiveRaycaster live;
  EXPECT_FALSE(live.view()->cast({0, 0, 0}, kUp));  // before the first commit
  const std::uint64_t key = (std::uint64_t{5} << 40) | 12345;
  const auto view = live.commit(upsert(key, facing_down(0, 0, 3)));
  ASSERT_EQ(view, live.view());
  EXPECT_EQ(view->size(), 1u);
  EXPECT_EQ(live.keys(), 1u);
  const auto hit = view->cast({0, 0, 0}, {0, 0, 2.5});  // non-unit direction: metres all the same
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance_m, 3.0, kTol);
  EXPECT_NEAR(hit->point.z(), 3.0, kTol);
  EXPECT_EQ(hit->key, key);
  EXPECT_EQ(hit->surfel_id, 12345u);  // the key truncated to 32 bits
  // Oblique ray: the exact point on the disc's plane; just outside the radius: a miss.
  const auto oblique = view->cast({0, 0, 0}, {0.02, -0.01, 1});
  ASSERT_TRUE(oblique);
  EXPECT_NEAR(oblique->point.x(), 0.06, kTol);
  EXPECT_NEAR(oblique->point.y(), -0.03, kTol);
  EXPECT_FALSE(view->cast({0.11, 0, 0}, kUp));
  EXPECT_TRUE(view->cast({0.09, 0, 0}, kUp));
  EXPECT_FALSE(view->cast({0, 0, 0}, kUp, 2.9));  // max distance in metres
}

TEST(LiveRaycaster, NearestDiscAcrossBlocksIsReported) {
  LiveRaycaster live({.block_size_m = 0.5f});
  DiscChanges c;
  c.upserted = {{1, facing_down(0, 0, 5)}, {2, facing_down(0, 0, 2)}, {3, facing_down(0, 0, 2.6f)}};
  const auto view = live.commit(c);
  EXPECT_EQ(live.last_commit().blocks, 3u);  // z = 2, 2.6 and 5 fall into three 0.5 m cells
  const auto up = view->cast({0, 0, 0}, kUp);
  ASSERT_TRUE(up);
  EXPECT_EQ(up->key, 2u);
  EXPECT_NEAR(up->distance_m, 2.0, kTol);
  const auto down = view->cast({0, 0, 10}, {0, 0, -1});  // from above, through the back of a disc
  ASSERT_TRUE(down);
  EXPECT_EQ(down->key, 1u);
  EXPECT_NEAR(down->distance_m, 5.0, kTol);
}

TEST(LiveRaycaster, MovedDiscIsHitWhereItMovedWithinAndAcrossBlocks) {
  LiveRaycaster live({.block_size_m = 1.f});
  const auto before = live.commit(upsert(7, facing_down(0.2f, 0.2f, 3.2f)));
  ASSERT_TRUE(before->cast({0.15, 0.2, 0}, kUp));
  // Within the same cell: refreshed in place.
  auto view = live.commit(upsert(7, facing_down(0.3f, 0.2f, 3.4f)));
  EXPECT_EQ(live.last_commit().blocks_rebuilt + live.last_commit().deltas_rebuilt, 1u);
  EXPECT_FALSE(view->cast({0.15, 0.2, 0}, kUp));  // 0.15 m from the new centre, radius 0.1
  auto hit = view->cast({0.3, 0.2, 0}, kUp);
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance_m, 3.4, kTol);
  // Into another cell: gone from the old block (which is then empty), present in the new one.
  view = live.commit(upsert(7, facing_down(2.5f, -1.5f, 4.f)));
  EXPECT_EQ(view->size(), 1u);
  EXPECT_EQ(live.last_commit().blocks, 1u);
  EXPECT_FALSE(view->cast({0.3, 0.2, 0}, kUp));
  hit = view->cast({2.5, -1.5, 0}, kUp);
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->key, 7u);
  EXPECT_NEAR(hit->distance_m, 4.0, kTol);
  EXPECT_EQ(live.keys(), 1u);
}

TEST(LiveRaycaster, RemovedDiscIsNoLongerHitAndAKeyCanComeBack) {
  LiveRaycaster live;
  DiscChanges c;
  c.upserted = {{10, facing_down(0, 0, 2)}, {11, facing_down(0, 0, 3)}, {12, facing_down(0.05f, 0, 2.02f)}};
  live.commit(c);
  // Removing the nearest two (same block, swap-with-last inside it) uncovers the third.
  DiscChanges r;
  r.removed = {10, 12};
  auto view = live.commit(r);
  EXPECT_EQ(view->size(), 1u);
  EXPECT_EQ(live.keys(), 1u);
  auto hit = view->cast({0, 0, 0}, kUp);
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->key, 11u);
  EXPECT_NEAR(hit->distance_m, 3.0, kTol);
  // Removing and upserting in one commit: the removal applies, the new key appears.
  DiscChanges both;
  both.removed = {11};
  both.upserted = {{13, facing_down(0, 0, 4)}};
  view = live.commit(both);
  hit = view->cast({0, 0, 0}, kUp);
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->key, 13u);
  EXPECT_NEAR(hit->distance_m, 4.0, kTol);
  // A removed key upserted again later is simply in the set again.
  view = live.commit(upsert(10, facing_down(0, 0, 1.5f)));
  hit = view->cast({0, 0, 0}, kUp);
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->key, 10u);
  EXPECT_NEAR(hit->distance_m, 1.5, kTol);
  EXPECT_EQ(live.keys(), 2u);
  view = live.commit(remove(10));
  view = live.commit(remove(13));
  EXPECT_EQ(view->size(), 0u);
  EXPECT_EQ(live.last_commit().blocks, 0u);
  EXPECT_FALSE(view->cast({0, 0, 0}, kUp));
}

TEST(LiveRaycaster, InvalidDiscKeepsItsKeyOutOfTheScene) {
  LiveRaycaster live;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  live.commit(upsert(1, facing_down(0, 0, 2)));
  // Key 1 turns invalid (non-finite centre): it leaves the scene but stays in the set.
  auto view = live.commit(upsert(1, facing_down(0, nan, 2)));
  EXPECT_EQ(view->size(), 0u);
  EXPECT_EQ(live.keys(), 1u);
  EXPECT_FALSE(view->cast({0, 0, 0}, kUp));
  DiscChanges bad;
  bad.upserted = {{2, {{0, 0, 1}, {0, 0, 0}, 0.1f}}, {3, facing_down(0, 0, 1.5f, 0.f)}};  // zero normal, radius 0
  view = live.commit(bad);
  EXPECT_EQ(view->size(), 0u);
  EXPECT_EQ(live.keys(), 3u);
  // Valid again, then removed: both legal.
  view = live.commit(upsert(2, facing_down(0, 0, 1)));
  ASSERT_TRUE(view->cast({0, 0, 0}, kUp));
  EXPECT_EQ(view->cast({0, 0, 0}, kUp)->key, 2u);
  DiscChanges r;
  r.removed = {1, 2, 3};
  view = live.commit(r);
  EXPECT_EQ(live.keys(), 0u);
  EXPECT_FALSE(view->cast({0, 0, 0}, kUp));
}

TEST(LiveRaycaster, BadChangesAreRejectedWithTheSetUnchanged) {
  LiveRaycaster live;
  DiscChanges c;
  c.upserted = {{1, facing_down(0, 0, 2)}, {2, facing_down(1, 0, 2)}};
  const auto before = live.commit(c);

  auto expect_rejected = [&](const DiscChanges& bad, const std::string& needle) {
    try {
      live.commit(bad);
      ADD_FAILURE() << "accepted: " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
    EXPECT_EQ(live.view(), before);
    EXPECT_EQ(live.keys(), 2u);
  };
  DiscChanges unknown;
  unknown.upserted = {{3, facing_down(0, 0, 1)}};
  unknown.removed = {1, 99};
  expect_rejected(unknown, "removed key 99 is not in the set");
  DiscChanges twice_removed;
  twice_removed.removed = {2, 2};
  expect_rejected(twice_removed, "key 2 appears twice");
  DiscChanges removed_and_upserted;
  removed_and_upserted.removed = {1};
  removed_and_upserted.upserted = {{1, facing_down(0, 0, 3)}};
  expect_rejected(removed_and_upserted, "key 1 appears twice");
  DiscChanges new_twice;
  new_twice.upserted = {{5, facing_down(0, 0, 1)}, {6, facing_down(0, 0, 1)}, {5, facing_down(0, 0, 1)}};
  expect_rejected(new_twice, "key 5 appears twice");
  expect_rejected(upsert(std::numeric_limits<std::uint64_t>::max(), facing_down(0, 0, 1)), "reserved");
  expect_rejected(remove(std::numeric_limits<std::uint64_t>::max() - 1), "reserved");

  // Nothing of the rejected commits stuck: key 3, 5 and 6 are new, 1 and 2 still removable.
  DiscChanges good;
  good.removed = {1, 2};
  good.upserted = {{3, facing_down(0, 0, 1)}, {5, facing_down(0, 0, 1.2f)}, {6, facing_down(0, 0, 1.4f)}};
  const auto after = live.commit(good);
  EXPECT_EQ(after->size(), 3u);
  EXPECT_EQ(after->cast({0, 0, 0}, kUp)->key, 3u);
  EXPECT_FALSE(after->cast({1, 0, 0}, kUp));

  EXPECT_THROW(LiveRaycaster({.block_size_m = 0.f}), std::invalid_argument);
  EXPECT_THROW(LiveRaycaster({.block_size_m = std::nanf("")}), std::invalid_argument);
  EXPECT_THROW(LiveRaycaster({.cells_per_block = 0}), std::invalid_argument);
  EXPECT_THROW(LiveRaycaster({.threads = 0}), std::invalid_argument);
}

TEST(LiveRaycaster, EmptyChangesKeepTheView) {
  LiveRaycaster live;
  const auto a = live.commit(upsert(1, facing_down(0, 0, 2)));
  const auto b = live.commit(DiscChanges{});
  EXPECT_EQ(a, b);
  EXPECT_EQ(live.last_commit().blocks_rebuilt, 0u);
}

TEST(LiveRaycaster, OldViewsStayValidAndUnchangedAfterLaterCommits) {
  std::shared_ptr<const GazeCaster> first, second;
  {
    LiveRaycaster live({.block_size_m = 0.25f});
    DiscChanges c;
    for (std::uint64_t k = 0; k < 100; ++k)
      c.upserted.push_back({k, facing_down(0.2f * static_cast<float>(k % 10), 0.2f * static_cast<float>(k / 10), 2.f, 0.05f)});
    first = live.commit(c);
    // Move every disc up by a metre, then remove half of them, then the rest.
    DiscChanges up;
    for (auto [k, d] : c.upserted) up.upserted.push_back({k, facing_down(d.center.x(), d.center.y(), 3.f, 0.05f)});
    second = live.commit(up);
    DiscChanges half, rest;
    for (std::uint64_t k = 0; k < 100; ++k) (k % 2 ? half : rest).removed.push_back(k);
    live.commit(half);
    const auto last = live.commit(rest);
    EXPECT_EQ(last->size(), 0u);
  }  // the caster itself is gone too
  EXPECT_EQ(first->size(), 100u);
  EXPECT_EQ(second->size(), 100u);
  for (std::uint64_t k = 0; k < 100; ++k) {
    const Eigen::Vector3d eye(0.2 * static_cast<double>(k % 10), 0.2 * static_cast<double>(k / 10), 0);
    const auto a = first->cast(eye, kUp), b = second->cast(eye, kUp);
    ASSERT_TRUE(a && b) << k;
    EXPECT_EQ(a->key, k);
    EXPECT_EQ(b->key, k);
    EXPECT_NEAR(a->distance_m, 2.0, kTol);
    EXPECT_NEAR(b->distance_m, 3.0, kTol);
  }
}

/// A random disc in a 4 × 3 × 4 m room, radius 1–4 cm, random orientation.
Disc random_disc(std::mt19937& rng) {
  std::uniform_real_distribution<float> x(-2.f, 2.f), y(0.f, 3.f), r(0.01f, 0.04f);
  std::normal_distribution<float> n;
  return {{x(rng), y(rng), x(rng)}, Eigen::Vector3f(n(rng), n(rng), n(rng)).normalized(), r(rng)};
}

/// Commits random changes (scattered and clustered: new discs, moves by up to 2 cm and across the
/// room, removals) and compares each view with a from-scratch build of the same set on random rays.
/// Sums the commits' base rebuilds (folds) and delta-grid builds into *folds and *deltas.
void check_against_full_rebuild(const LiveRaycasterConfig& config, std::size_t* folds = nullptr,
                                std::size_t* deltas = nullptr) {
  std::size_t folds_sum = 0, deltas_sum = 0;
  if (!folds) folds = &folds_sum;
  if (!deltas) deltas = &deltas_sum;
  std::mt19937 rng(42);
  std::mt19937_64 keys(7);
  LiveRaycaster live(config);
  std::unordered_map<std::uint64_t, Disc> set;
  std::vector<std::uint64_t> in_set;
  std::uniform_real_distribution<float> jitter(-0.02f, 0.02f);
  for (int round = 0; round < 8; ++round) {
    DiscChanges c;
    std::unordered_map<std::uint64_t, bool> touched;
    const std::size_t adds = round == 0 ? 20000 : 2000;
    for (std::size_t i = 0; i < adds; ++i) {
      Disc d = random_disc(rng);
      if (round % 2 == 1) d.center = d.center * 0.1f + Eigen::Vector3f(1.f, 1.f, 1.f);  // a cluster
      const std::uint64_t k = keys();
      c.upserted.push_back({k, d});
      touched[k] = true;
    }
    for (std::size_t i = 0; round > 0 && i < 1500; ++i) {
      const std::uint64_t k = in_set[std::uniform_int_distribution<std::size_t>(0, in_set.size() - 1)(rng)];
      if (touched.count(k)) continue;
      touched[k] = true;
      const int what = static_cast<int>(i % 3);
      if (what == 0) {
        c.removed.push_back(k);
      } else {
        Disc d = set.at(k);
        if (what == 1) d.center += Eigen::Vector3f(jitter(rng), jitter(rng), jitter(rng));
        else d = random_disc(rng);
        c.upserted.push_back({k, d});
      }
    }
    const auto view = live.commit(c);
    *folds += live.last_commit().blocks_rebuilt, *deltas += live.last_commit().deltas_rebuilt;
    EXPECT_LE(live.last_commit().delta_discs, live.last_commit().discs);
    for (std::uint64_t k : c.removed) set.erase(k);
    for (const auto& [k, d] : c.upserted) set[k] = d;
    in_set.clear();
    std::vector<Disc> discs;
    for (const auto& [k, d] : set) in_set.push_back(k), discs.push_back(d);
    EXPECT_EQ(view->size(), set.size());
    EXPECT_EQ(live.keys(), set.size());
    if (::testing::Test::HasFailure()) return;
    GazeRaycaster full;
    full.build(discs);

    std::size_t hits = 0, rim = 0;
    std::normal_distribution<double> g;
    for (int ray = 0; ray < 3000; ++ray) {
      const Eigen::Vector3d eye(g(rng), 1.5 + 0.5 * g(rng), g(rng));
      Eigen::Vector3d dir(g(rng), g(rng), g(rng));
      if (ray % 3 == 0) dir = Eigen::Vector3d(1, 1, 1) - eye + 0.1 * dir;  // into the cluster
      const auto a = view->cast(eye, dir), b = full.cast(eye, dir);
      // Float rounding differs between Embree's disc test and the live caster's: a ray through
      // the very rim of a disc may hit in one and miss in the other. Such a hit is allowed to
      // differ (its point lies within 0.1 % of the radius from the rim); any other may not.
      auto disc_of_live = [&](const GazeHit& h) { return set.at(h.key); };
      auto disc_of_full = [&](const GazeHit& h) { return discs[h.surfel_id]; };
      auto on_rim = [](const GazeHit& h, const Disc& d) {
        const double off = (h.point - d.center.cast<double>()).norm();
        return std::abs(off - d.radius_m) <= 1e-3 * d.radius_m + 1e-6;
      };
      const bool a_first = a && (!b || a->distance_m < b->distance_m - 1e-5);
      const bool b_first = b && (!a || b->distance_m < a->distance_m - 1e-5);
      if (a_first || b_first) {
        ++rim;
        if (a_first) {
          ASSERT_TRUE(on_rim(*a, disc_of_live(*a))) << "round " << round << " ray " << ray;
        } else {
          ASSERT_TRUE(on_rim(*b, disc_of_full(*b))) << "round " << round << " ray " << ray;
        }
        continue;
      }
      if (!a) continue;
      ++hits;
      if (std::abs(a->distance_m - b->distance_m) > 1e-7) continue;  // not a tie
      EXPECT_EQ(a->key, in_set[b->surfel_id]) << "round " << round << " ray " << ray;
    }
    EXPECT_LE(rim, 3u) << "round " << round;
    EXPECT_GT(hits, 1000u) << "round " << round;  // the rays do test something
  }
}

TEST(LiveRaycaster, MatchesAFromScratchBuildOnRandomRaysSmallBlocks) {
  check_against_full_rebuild({.block_size_m = 0.25f, .cells_per_block = 16});
}

TEST(LiveRaycaster, MatchesAFromScratchBuildOnRandomRaysLargeCoarseBlocks) {
  check_against_full_rebuild({.block_size_m = 1.f, .cells_per_block = 4});
}

TEST(LiveRaycaster, MatchesAFromScratchBuildWhenDeltasFoldOften) {
  // Small deltas: most changed blocks fold their delta into a new base in the same commit.
  std::size_t folds = 0, deltas = 0;
  check_against_full_rebuild({.block_size_m = 0.5f, .cells_per_block = 16, .delta_min = 4, .delta_fraction = 0.02f},
                             &folds, &deltas);
  EXPECT_GT(folds, 100u);
  EXPECT_GT(deltas, 100u);
}

TEST(LiveRaycaster, MatchesAFromScratchBuildWhenEverythingStaysInDeltas) {
  // Deltas never fold: every disc lives in a delta grid, every change masks or edits one.
  std::size_t folds = 0, deltas = 0;
  check_against_full_rebuild({.block_size_m = 0.5f, .cells_per_block = 16, .delta_min = 1'000'000}, &folds, &deltas);
  EXPECT_EQ(folds, 0u);
  EXPECT_GT(deltas, 100u);
}

// Readers cast against whatever view is current while the writer commits: every view they see
// answers for the plane it was committed with (no half-applied commit, no freed block).
TEST(LiveRaycaster, ConcurrentCastsDuringCommitsSeeWholeCommits) {
  LiveRaycaster live({.block_size_m = 0.25f});
  struct Published {
    std::shared_ptr<const GazeCaster> view;
    double z = 0;
  };
  std::mutex m;
  Published current;
  auto plane = [](float z) {
    DiscChanges c;
    for (int i = 0; i < 40; ++i)
      for (int j = 0; j < 40; ++j)
        c.upserted.push_back({static_cast<std::uint64_t>(i * 40 + j), facing_down(0.05f * static_cast<float>(i - 20), 0.05f * static_cast<float>(j - 20), z, 0.04f)});
    return c;
  };
  current = {live.commit(plane(1.f)), 1.0};
  std::atomic<bool> stop{false};
  std::atomic<std::size_t> casts{0}, wrong{0};
  std::vector<std::thread> readers;
  for (int t = 0; t < 2; ++t)
    readers.emplace_back([&, t] {
      std::mt19937 rng(static_cast<unsigned>(t));
      std::uniform_real_distribution<double> u(-0.9, 0.9);
      while (!stop) {
        Published p;
        {
          std::lock_guard lock(m);
          p = current;
        }
        const auto hit = p.view->cast({u(rng), u(rng), 0}, kUp);
        if (!hit || std::abs(hit->distance_m - p.z) > kTol) ++wrong;
        ++casts;
      }
    });
  for (int n = 1; n <= 60; ++n) {
    const double z = 1.0 + 0.01 * n;
    auto view = live.commit(plane(static_cast<float>(z)));
    std::lock_guard lock(m);
    current = {std::move(view), z};
  }
  stop = true;
  for (auto& r : readers) r.join();
  EXPECT_GT(casts.load(), 0u);
  EXPECT_EQ(wrong.load(), 0u);
}

}  // namespace
}  // namespace fovea::server
