// The compact postings and word counts against plain containers: whatever the order of
// insertion, the gaps between places or the size of the counts, they give back exactly what
// was put in.

#include <gtest/gtest.h>

#include <map>
#include <random>

#include "fabmap/postings_list.hpp"

namespace fabmap {
namespace {

std::vector<std::pair<PlaceId, std::uint32_t>> contents(const PostingsList& list, PlaceId begin = 0,
                                                        PlaceId end = ~PlaceId{0}) {
  std::vector<std::pair<PlaceId, std::uint32_t>> out;
  list.forEach(begin, end, [&](PlaceId p, std::uint32_t n) { out.emplace_back(p, n); });
  return out;
}

std::vector<std::pair<PlaceId, std::uint32_t>> contents(const std::map<PlaceId, std::uint32_t>& m,
                                                        PlaceId begin = 0,
                                                        PlaceId end = ~PlaceId{0}) {
  std::vector<std::pair<PlaceId, std::uint32_t>> out;
  for (auto it = m.lower_bound(begin); it != m.end() && it->first < end; ++it) out.push_back(*it);
  return out;
}

// Places drawn in several regimes: mostly appended in order (a growing map), some inserted
// before (a loop closure adding a word to an old place), with gaps from 1 to beyond 16 bits,
// and counts from 1 to beyond one byte.
void randomOperations(std::uint64_t seed, std::size_t operations) {
  std::mt19937_64 rng(seed);
  PostingsList list;
  std::map<PlaceId, std::uint32_t> reference;
  PlaceId next = 0;
  for (std::size_t k = 0; k < operations; ++k) {
    PlaceId place;
    const auto kind = rng() % 10;
    if (kind < 6 || reference.empty()) {
      const std::uint32_t gaps[] = {1, 3, 40, 1000, 70000, 300000};
      next += 1 + static_cast<PlaceId>(rng() % gaps[rng() % 6]);
      place = next;
    } else if (kind < 8) {
      place = static_cast<PlaceId>(rng() % (next + 1));  // anywhere, often between entries
    } else {
      auto it = reference.begin();  // an existing entry: its count changes
      std::advance(it, static_cast<long>(rng() % reference.size()));
      place = it->first;
    }
    const std::uint32_t count =
        rng() % 20 == 0 ? 250 + static_cast<std::uint32_t>(rng() % 20)  // around the escape
                        : 1 + static_cast<std::uint32_t>(rng() % 6);
    const bool added = list.set(place, count);
    EXPECT_EQ(added, !reference.contains(place)) << "place " << place;
    reference[place] = count;
    ASSERT_EQ(list.size(), reference.size());
  }
  ASSERT_EQ(contents(list), contents(reference));
  // Walked in consecutive ranges from a cursor: the same postings, each once.
  for (int r = 0; r < 5; ++r) {
    PlaceId at = static_cast<PlaceId>(rng() % (next + 2));
    const PlaceId from = at;
    auto cursor = list.cursorAt(at);
    std::vector<std::pair<PlaceId, std::uint32_t>> walked;
    while (at <= next) {
      const PlaceId to = at + 1 + static_cast<PlaceId>(rng() % 200000);
      list.walk(cursor, to, [&](PlaceId p, std::uint32_t n) { walked.emplace_back(p, n); });
      at = to;
    }
    ASSERT_EQ(walked, contents(reference, from));
  }
  for (int r = 0; r < 50; ++r) {
    const PlaceId a = static_cast<PlaceId>(rng() % (next + 2)),
                  b = static_cast<PlaceId>(rng() % (next + 2));
    const PlaceId lo = std::min(a, b), hi = std::max(a, b);
    ASSERT_EQ(contents(list, lo, hi), contents(reference, lo, hi)) << lo << ".." << hi;
  }
}

TEST(PostingsList, GivesBackExactlyWhatWasSetWhateverTheOrderGapsAndCounts) {
  for (std::uint64_t seed = 1; seed <= 20; ++seed) randomOperations(seed, 3000);
}

TEST(PostingsList, AppendsInPlaceOrderTakeThreeBytesAPosting) {
  PostingsList list;
  for (PlaceId p = 0; p < 100000; ++p) list.set(p * 7, 1 + p % 3);
  EXPECT_EQ(list.size(), 100000u);
  EXPECT_EQ(list.blocks(), 100000u / PostingsList::kBlockEntries + 1);
  EXPECT_LT(list.memoryBytes(), 100000u * 4);  // 3 bytes, the blocks, a quarter of slack at most
  std::size_t seen = 0;
  list.forEach([&](PlaceId p, std::uint32_t n) {
    EXPECT_EQ(p, seen * 7);
    EXPECT_EQ(n, 1 + seen % 3);
    ++seen;
  });
  EXPECT_EQ(seen, 100000u);
}

TEST(PostingsList, InsertionsBeforeEveryBlockSplitItInsteadOfGrowingIt) {
  PostingsList list;
  for (PlaceId p = 0; p < 4096; ++p) list.set(2 * p + 1, 1);
  for (PlaceId p = 0; p < 4096; ++p) list.set(2 * p, 2);  // every gap filled from below
  EXPECT_EQ(list.size(), 8192u);
  EXPECT_LE(list.blocks(), 8192u / PostingsList::kBlockEntries + 1);
  PlaceId expected = 0;
  list.forEach([&](PlaceId p, std::uint32_t n) {
    EXPECT_EQ(p, expected);
    EXPECT_EQ(n, p % 2 ? 1u : 2u);
    ++expected;
  });
}

TEST(PostingsList, WalksThePlacesOfEveryPostingInRangesFromACursor) {
  PostingsList list;
  std::vector<PlaceId> expected;
  for (PlaceId p = 5; p < 400000; p += 1 + p % 977) {
    list.set(p, 1 + p % 300);
    expected.push_back(p);
  }
  for (PlaceId step : {1u, 1000u, 65536u, 200000u}) {
    std::vector<PlaceId> walked;
    PostingsList::Cursor cursor = list.cursorAt(0);
    for (PlaceId end = step; end < 400000 + step; end += step) {
      list.walkPlaces(cursor, end, [&](PlaceId p) {
        EXPECT_LT(p, end);
        walked.push_back(p);
      });
    }
    EXPECT_EQ(walked, expected) << "ranges of " << step;
  }
}

TEST(PostingsList, RefusesACountOfZero) {
  PostingsList list;
  EXPECT_THROW(list.set(3, 0), Error);
  EXPECT_TRUE(list.empty());
}

TEST(PackedCounts, RoundTripsWordIdsAndCountsOfAnySize) {
  std::mt19937_64 rng(7);
  for (int t = 0; t < 200; ++t) {
    std::vector<WordCount> counts;
    WordId w = static_cast<WordId>(rng() % 3);
    const std::size_t n = rng() % 400;
    for (std::size_t k = 0; k < n; ++k) {
      const std::uint32_t count = rng() % 10 == 0 ? static_cast<std::uint32_t>(rng()) | 1u
                                                  : 1 + static_cast<std::uint32_t>(rng() % 5);
      counts.push_back({w, count});
      const WordId gap = rng() % 50 == 0 ? static_cast<WordId>(rng() % 5000000) : 1 + rng() % 60;
      if (w > 0xFFFFFFFFu - gap - 1) break;
      w += gap;
    }
    const PackedCounts packed(counts);
    EXPECT_EQ(packed.size(), counts.size());
    EXPECT_EQ(packed.unpack(), counts);
  }
  EXPECT_TRUE(PackedCounts(std::vector<WordCount>{}).unpack().empty());
}

TEST(PackedCounts, TakesAboutTwoBytesAWordAtTheScaleSetting) {
  // ~300 of 10,000 words seen once each: gaps of ~33 and counts of 1, one byte each.
  std::vector<WordCount> counts;
  for (WordId w = 5; w < 10000; w += 33) counts.push_back({w, 1});
  const PackedCounts packed(counts);
  EXPECT_LE(packed.memoryBytes(), 2 * counts.size() + 1);
}

}  // namespace
}  // namespace fabmap
