#include "fabmap/postings_list.hpp"

#include <cassert>

#include "fabmap/types.hpp"

namespace fabmap {

namespace {
// Room for one more entry, growing by a quarter instead of the library's doubling: a map's
// postings are most of its memory, and they grow one place at a time.
template <typename T>
void roomForOne(std::vector<T>& v) {
  if (v.size() == v.capacity()) v.reserve(v.size() + v.size() / 4 + 8);
}
}  // namespace

std::size_t PostingsList::blockAtOrAfter(PlaceId place) const {
  std::size_t lo = 0, hi = blocks_.size();
  while (lo < hi) {
    const std::size_t mid = lo + (hi - lo) / 2;
    if (lastOf(mid) < place) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  return lo;
}

PostingsList::Cursor PostingsList::cursorAt(PlaceId place) const {
  Cursor c;
  c.block = blockAtOrAfter(place);
  if (c.block == blocks_.size()) {
    c.entry = offset_.size();
    return c;
  }
  const PlaceId first = blocks_[c.block].first;
  const auto begin = offset_.begin() + blocks_[c.block].start;
  const auto end = offset_.begin() + static_cast<std::ptrdiff_t>(blockEnd(c.block));
  c.entry = place <= first
                ? blocks_[c.block].start
                : static_cast<std::size_t>(
                      std::lower_bound(begin, end, static_cast<std::uint16_t>(place - first)) -
                      offset_.begin());
  return c;
}

std::uint32_t PostingsList::largeCount(PlaceId place) const {
  const auto it = std::lower_bound(large_.begin(), large_.end(), place,
                                   [](const auto& e, PlaceId p) { return e.first < p; });
  assert(it != large_.end() && it->first == place);
  return it->second;
}

void PostingsList::setCount(std::size_t i, PlaceId place, std::uint32_t count) {
  auto it = std::lower_bound(large_.begin(), large_.end(), place,
                             [](const auto& e, PlaceId p) { return e.first < p; });
  const bool stored = it != large_.end() && it->first == place;
  if (count >= kLarge) {
    count_[i] = kLarge;
    if (stored) {
      it->second = count;
    } else {
      large_.insert(it, {place, count});  // rare: a place seen 255 times or more
    }
  } else {
    count_[i] = static_cast<std::uint8_t>(count);
    if (stored) large_.erase(it);
  }
}

void PostingsList::insertEntry(std::size_t b, std::size_t at, PlaceId place, std::uint32_t count) {
  roomForOne(offset_);
  roomForOne(count_);
  offset_.insert(offset_.begin() + static_cast<std::ptrdiff_t>(at),
                 static_cast<std::uint16_t>(place - blocks_[b].first));
  count_.insert(count_.begin() + static_cast<std::ptrdiff_t>(at), 0);
  for (std::size_t k = b + 1; k < blocks_.size(); ++k) ++blocks_[k].start;
  setCount(at, place, count);
}

void PostingsList::insertBlock(std::size_t b, PlaceId place, std::uint32_t count) {
  const std::size_t at = b < blocks_.size() ? blocks_[b].start : offset_.size();
  roomForOne(blocks_);
  blocks_.insert(blocks_.begin() + static_cast<std::ptrdiff_t>(b),
                 Block{place, static_cast<std::uint32_t>(at)});
  insertEntry(b, at, place, count);
}

void PostingsList::splitIfLarge(std::size_t b) {
  const std::size_t start = blocks_[b].start, end = blockEnd(b);
  if (end - start <= 2 * kBlockEntries) return;
  const std::size_t mid = start + (end - start) / 2;
  const std::uint16_t base = offset_[mid];
  roomForOne(blocks_);
  for (std::size_t i = mid; i < end; ++i)
    offset_[i] = static_cast<std::uint16_t>(offset_[i] - base);
  blocks_.insert(blocks_.begin() + static_cast<std::ptrdiff_t>(b + 1),
                 Block{blocks_[b].first + base, static_cast<std::uint32_t>(mid)});
}

bool PostingsList::set(PlaceId place, std::uint32_t count) {
  if (count == 0) throw Error("postings list: a posting's count must be at least 1");
  if (blocks_.empty() || place > lastOf(blocks_.size() - 1)) {
    const std::size_t b = blocks_.size();
    if (b > 0 && offset_.size() - blocks_[b - 1].start < kBlockEntries &&
        place - blocks_[b - 1].first <= kMaxOffset) {
      roomForOne(offset_);
      roomForOne(count_);
      offset_.push_back(static_cast<std::uint16_t>(place - blocks_[b - 1].first));
      count_.push_back(0);
      setCount(offset_.size() - 1, place, count);
    } else {
      insertBlock(b, place, count);
    }
    return true;
  }
  const std::size_t b = blockAtOrAfter(place);  // exists: place <= the last place
  Block& block = blocks_[b];
  if (place >= block.first) {
    const auto begin = offset_.begin() + block.start;
    const auto end = offset_.begin() + static_cast<std::ptrdiff_t>(blockEnd(b));
    const auto key = static_cast<std::uint16_t>(place - block.first);
    const auto it = std::lower_bound(begin, end, key);
    const auto at = static_cast<std::size_t>(it - offset_.begin());
    if (it != end && *it == key) {
      setCount(at, place, count);
      return false;
    }
    insertEntry(b, at, place, count);
    splitIfLarge(b);
    return true;
  }
  // Between block b - 1 and block b: at the end of the one before, at the start of this one
  // (its offsets moved up), or alone in a block of its own.
  if (b > 0 && place - blocks_[b - 1].first <= kMaxOffset) {
    insertEntry(b - 1, block.start, place, count);
    splitIfLarge(b - 1);
  } else if (lastOf(b) - place <= kMaxOffset) {
    const auto shift = static_cast<std::uint16_t>(block.first - place);
    for (std::size_t i = block.start; i < blockEnd(b); ++i)
      offset_[i] = static_cast<std::uint16_t>(offset_[i] + shift);
    block.first = place;
    insertEntry(b, block.start, place, count);
    splitIfLarge(b);
  } else {
    insertBlock(b, place, count);
  }
  return true;
}

PackedCounts::PackedCounts(const std::vector<WordCount>& counts)
    : size_(static_cast<std::uint32_t>(counts.size())) {
  auto write = [this](std::uint32_t v) {
    while (v >= 0x80) {
      bytes_.push_back(static_cast<std::uint8_t>(v | 0x80));
      v >>= 7;
    }
    bytes_.push_back(static_cast<std::uint8_t>(v));
  };
  WordId previous = 0;
  for (const auto& c : counts) {
    write(c.word - previous);
    write(c.count);
    previous = c.word;
  }
  bytes_.shrink_to_fit();
}

std::vector<WordCount> PackedCounts::unpack() const {
  std::vector<WordCount> out;
  out.reserve(size_);
  forEach([&out](WordId w, std::uint32_t n) { out.push_back({w, n}); });
  return out;
}

}  // namespace fabmap
