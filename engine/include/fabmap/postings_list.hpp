#pragma once
// The compact storage behind the inverted index: one word's postings (the places that saw it,
// with how often), and one place's word counts.
//
// A map of a million places at ~300 words holds ~3e8 postings and as many word counts; at
// 8 bytes each (a 32-bit place or word id and a 32-bit count) that is ~5 GB. Both are stored
// here in ~3 bytes or less per entry, with no loss:
// - a postings list is cut into blocks of consecutive places; a block keeps its first place
//   id in full and each entry as a 16-bit offset from it, and each count in one byte (counts
//   of 255 and more, a place seen that often, are kept exactly on the side);
// - a place's word counts are a byte stream of LEB128 varints: the gap to the previous word
//   id, then the count (1 byte each for nearly every word).
// Both give back exactly what was put in: the likelihoods computed from them are the same to
// the bit as from plain arrays.

#include <algorithm>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include "fabmap/place_model.hpp"

// For the callbacks of the postings walks, the innermost loops of a query: GCC otherwise
// keeps a large lambda out of line and pays a call per posting.
#define FABMAP_INLINE_CALLBACK __attribute__((always_inline))

namespace fabmap {

using PlaceId = std::uint32_t;

class PostingsList {
 public:
  std::size_t size() const { return offset_.size(); }
  bool empty() const { return offset_.empty(); }

  // Sets the count of `place` (>= 1), adding the place when the list lacks it; true when it
  // was added. Appending a place after the last one, the common case, is O(1); an insertion
  // in the middle moves the entries after it, as a sorted array would.
  bool set(PlaceId place, std::uint32_t count);

  // Calls f(place, count) for every posting with begin <= place < end, in place order.
  // Place id 0xFFFFFFFF is reserved: the open-ended walks below end before it.
  template <typename F>
  void forEach(PlaceId begin, PlaceId end, F&& f) const {
    Cursor cursor = begin == 0 ? Cursor{} : cursorAt(begin);
    walk(cursor, end, std::forward<F>(f));
  }
  template <typename F>
  void forEach(F&& f) const {
    forEach(0, ~PlaceId{0}, std::forward<F>(f));
  }

  // A position in the list, for walking it in consecutive ranges of places (a pass over a
  // large map tile by tile, so that its per-place arrays stay in cache).
  struct Cursor {
    std::size_t block = 0, entry = 0;  // the next posting to visit
  };
  Cursor cursorAt(PlaceId place) const;  // at the first posting with a place >= `place`
  // Calls f(place, count) for the postings from `cursor` with a place < end, and leaves the
  // cursor at the first one not visited.
  template <typename F>
  void walk(Cursor& cursor, PlaceId end, F&& f) const {
    walkEntries<true>(cursor, end, std::forward<F>(f));
  }
  // As walk, calling f(place) only: for a word every place of which has the same count.
  template <typename F>
  void walkPlaces(Cursor& cursor, PlaceId end, F&& f) const {
    walkEntries<false>(cursor, end, std::forward<F>(f));
  }

  // Asks for the lines a walk from `cursor` reads first: each list a query walks (and, on a
  // map walked in tiles, each list at each tile) starts with a cache miss of its own, which a
  // walk can overlap with the lists before it.
  void prefetch(const Cursor& cursor) const {
    // Addresses from the cursor alone: reading the block to find its first entry would be the
    // very miss this is meant to overlap (a fresh cursor's entry 0 is the list's first).
    if (cursor.block >= blocks_.size()) return;  // walked to its end
    __builtin_prefetch(blocks_.data() + cursor.block);
    __builtin_prefetch(offset_.data() + cursor.entry);
  }

  std::size_t memoryBytes() const {
    return blocks_.capacity() * sizeof(Block) + offset_.capacity() * sizeof(std::uint16_t) +
           count_.capacity() + large_.capacity() * sizeof(large_[0]);
  }
  // How many blocks the list is cut into (for tests of the block sizes).
  std::size_t blocks() const { return blocks_.size(); }

  // Entries a block takes by appending; an insertion in the middle may grow one to twice
  // this before it is split.
  static constexpr std::size_t kBlockEntries = 128;

 private:
  struct Block {
    PlaceId first;        // place id of its first entry (offset 0)
    std::uint32_t start;  // index of its first entry in offset_/count_
  };
  static constexpr std::uint8_t kLarge = 255;  // the count is in large_
  static constexpr std::uint32_t kMaxOffset = 0xFFFF;

  template <bool kCounts, typename F>
  void walkEntries(Cursor& cursor, PlaceId end, F&& f) const {
    const std::uint16_t* offset = offset_.data();
    const std::uint8_t* count = count_.data();
    const std::size_t blocks = blocks_.size();
    auto visit = [&](std::size_t i, PlaceId place) FABMAP_INLINE_CALLBACK {
      if constexpr (kCounts) {
        f(place, count[i] != kLarge ? std::uint32_t{count[i]} : largeCount(place));
      } else {
        f(place);
      }
    };
    for (; cursor.block < blocks; ++cursor.block) {
      const PlaceId first = blocks_[cursor.block].first;
      const std::size_t stop =
          cursor.block + 1 < blocks ? blocks_[cursor.block + 1].start : offset_.size();
      std::size_t i = std::max<std::size_t>(cursor.entry, blocks_[cursor.block].start);
      if (first + offset[stop - 1] < end) {  // the rest of the block: no checks
        for (; i < stop; ++i) visit(i, first + offset[i]);
        cursor.entry = stop;
        continue;
      }
      for (; i < stop; ++i) {
        const PlaceId place = first + offset[i];
        if (place >= end) {
          cursor.entry = i;
          return;
        }
        visit(i, place);
      }
      cursor.entry = stop;
    }
  }
  std::size_t blockEnd(std::size_t b) const {
    return b + 1 < blocks_.size() ? blocks_[b + 1].start : offset_.size();
  }
  PlaceId lastOf(std::size_t b) const { return blocks_[b].first + offset_[blockEnd(b) - 1]; }
  // The first block whose last place is >= place (blocks_.size() when none).
  std::size_t blockAtOrAfter(PlaceId place) const;
  std::uint32_t largeCount(PlaceId place) const;
  void setCount(std::size_t i, PlaceId place, std::uint32_t count);
  void insertEntry(std::size_t b, std::size_t at, PlaceId place, std::uint32_t count);
  void insertBlock(std::size_t b, PlaceId place, std::uint32_t count);  // one entry, before b
  void splitIfLarge(std::size_t b);

  std::vector<Block> blocks_;
  std::vector<std::uint16_t> offset_;
  std::vector<std::uint8_t> count_;
  std::vector<std::pair<PlaceId, std::uint32_t>> large_;  // sorted by place
};

// A place's word counts (PlaceModel::counts) as a byte stream; see above.
class PackedCounts {
 public:
  PackedCounts() = default;
  explicit PackedCounts(const std::vector<WordCount>& counts);

  std::size_t size() const { return size_; }  // words
  std::vector<WordCount> unpack() const;
  // Calls f(word, count) for every word, ascending.
  template <typename F>
  void forEach(F&& f) const {
    const std::uint8_t* p = bytes_.data();
    WordId word = 0;
    for (std::uint32_t k = 0; k < size_; ++k) {
      word += read(p);
      f(word, read(p));
    }
  }
  std::size_t memoryBytes() const { return bytes_.capacity(); }

 private:
  static std::uint32_t read(const std::uint8_t*& p) {
    std::uint32_t v = 0;
    for (int shift = 0;; shift += 7) {
      const std::uint8_t b = *p++;
      v |= static_cast<std::uint32_t>(b & 0x7F) << shift;
      if (!(b & 0x80)) return v;
    }
  }
  std::vector<std::uint8_t> bytes_;
  std::uint32_t size_ = 0;
};

}  // namespace fabmap
