#include "formats/npz.hpp"

#include <algorithm>
#include <cstring>
#include <zlib.h>

#include "formats/error.hpp"
#include "formats/files.hpp"

namespace h3d::npz {
namespace {

constexpr std::uint32_t kLocal = 0x04034b50, kCentral = 0x02014b50, kEnd = 0x06054b50;
constexpr std::uint32_t kEnd64 = 0x06064b50, kEnd64Locator = 0x07064b50;

std::uint64_t le(const std::string& b, std::size_t at, int n) {
  std::uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<std::size_t>(i)]);
  return v;
}

void put(std::string& out, std::uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out += static_cast<char>((v >> (8 * i)) & 0xFF);
}

struct Entry {
  std::string name;
  std::uint16_t method = 0, flags = 0;
  std::uint32_t crc = 0;
  std::uint64_t csize = 0, usize = 0, offset = 0;
};

std::string inflate_raw(const std::string& in, std::size_t usize, const std::string& what) {
  std::string out(usize, '\0');
  z_stream z{};
  if (inflateInit2(&z, -15) != Z_OK) throw Error(what + ": the decompressor could not start");
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  const int rc = inflate(&z, Z_FINISH);
  const std::size_t got = z.total_out;
  inflateEnd(&z);
  if (rc != Z_STREAM_END || got != usize) throw Error(what + ": the compressed data is damaged");
  return out;
}

}  // namespace

std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc) {
  const auto* p = static_cast<const Bytef*>(data);
  uLong c = crc;
  while (size > 0) {  // zlib takes uInt lengths
    const uInt n = static_cast<uInt>(std::min<std::size_t>(size, 1u << 30));
    c = ::crc32(c, p, n);
    p += n;
    size -= n;
  }
  return static_cast<std::uint32_t>(c);
}

Archive Archive::load(const std::string& path) { return parse(files::read_text(path), path); }

Archive Archive::parse(const std::string& b, const std::string& name) {
  Archive a;
  a.path_ = name;
  auto fail = [&](const std::string& why) -> void { throw Error(name, why); };
  const std::size_t n = b.size();
  if (n >= 6 && b.compare(0, 6, "\x93NUMPY") == 0) fail("is a single .npy array, not an .npz archive");
  if (n < 22 || le(b, 0, 4) != kLocal) {
    if (n == 0) fail("empty file (0 bytes), not an .npz archive");
    fail("not an .npz archive (no zip signature)");
  }
  // End of central directory: the last signature within the final 64 KiB + 22 bytes.
  std::size_t eocd = std::string::npos;
  for (std::size_t i = n - 22 + 1; i-- > (n > 65557 ? n - 65557 : 0);) {
    if (le(b, i, 4) == kEnd) {
      eocd = i;
      break;
    }
  }
  if (eocd == std::string::npos) fail("truncated .npz archive: its central directory is missing");
  std::uint64_t count = le(b, eocd + 10, 2), cd_size = le(b, eocd + 12, 4), cd_off = le(b, eocd + 16, 4);
  if (count == 0xFFFF || cd_size == 0xFFFFFFFF || cd_off == 0xFFFFFFFF) {
    if (eocd < 20 || le(b, eocd - 20, 4) != kEnd64Locator) fail("damaged zip64 archive: no zip64 locator");
    const std::uint64_t z64 = le(b, eocd - 20 + 8, 8);
    if (z64 + 56 > n || le(b, static_cast<std::size_t>(z64), 4) != kEnd64)
      fail("damaged zip64 archive: bad zip64 end record");
    count = le(b, static_cast<std::size_t>(z64) + 32, 8);
    cd_size = le(b, static_cast<std::size_t>(z64) + 40, 8);
    cd_off = le(b, static_cast<std::size_t>(z64) + 48, 8);
  }
  if (cd_off > n || cd_size > n - cd_off) fail("truncated or damaged .npz archive: central directory out of the file");
  std::vector<Entry> entries;
  std::size_t p = static_cast<std::size_t>(cd_off);
  for (std::uint64_t k = 0; k < count; ++k) {
    if (p + 46 > n || le(b, p, 4) != kCentral) fail("damaged .npz archive: bad central directory entry");
    Entry e;
    e.flags = static_cast<std::uint16_t>(le(b, p + 8, 2));
    e.method = static_cast<std::uint16_t>(le(b, p + 10, 2));
    e.crc = static_cast<std::uint32_t>(le(b, p + 16, 4));
    e.csize = le(b, p + 20, 4);
    e.usize = le(b, p + 24, 4);
    const std::size_t nl = le(b, p + 28, 2), xl = le(b, p + 30, 2), cl = le(b, p + 32, 2);
    e.offset = le(b, p + 42, 4);
    if (p + 46 + nl + xl + cl > n) fail("damaged .npz archive: central directory entry out of the file");
    e.name = b.substr(p + 46, nl);
    // zip64 extra field: the 64-bit values of the fields that are all ones, in this order.
    for (std::size_t x = p + 46 + nl; x + 4 <= p + 46 + nl + xl;) {
      const std::uint64_t id = le(b, x, 2), len = le(b, x + 2, 2);
      if (x + 4 + len > p + 46 + nl + xl) break;
      if (id == 1) {
        std::size_t f = x + 4;
        auto take = [&](std::uint64_t& v) {
          if (v == 0xFFFFFFFF && f + 8 <= x + 4 + len) v = le(b, f, 8), f += 8;
        };
        take(e.usize);
        take(e.csize);
        take(e.offset);
      }
      x += 4 + len;
    }
    entries.push_back(e);
    p += 46 + nl + xl + cl;
  }
  for (const Entry& e : entries) {
    const std::string what = "entry '" + e.name + "'";
    if (e.flags & 1) fail(what + " is encrypted");
    if (e.method != 0 && e.method != 8)
      fail(what + " uses compression method " + std::to_string(e.method) + " (stored and deflate are supported)");
    const std::size_t lh = static_cast<std::size_t>(e.offset);
    if (lh + 30 > n || le(b, lh, 4) != kLocal) fail(what + ": damaged local header");
    const std::size_t data = lh + 30 + le(b, lh + 26, 2) + le(b, lh + 28, 2);
    if (data > n || e.csize > n - data) fail(what + ": truncated data");
    std::string bytes = b.substr(data, static_cast<std::size_t>(e.csize));
    if (e.method == 8) {
      if (e.usize > (std::uint64_t{1} << 34)) fail(what + ": implausible uncompressed size");
      try {
        bytes = inflate_raw(bytes, static_cast<std::size_t>(e.usize), what);
      } catch (const Error& err) {
        fail(err.what());
      }
    } else if (e.usize != e.csize) {
      fail(what + ": stored entry with differing sizes");
    }
    if (crc32(bytes.data(), bytes.size()) != e.crc) fail(what + ": CRC mismatch (the archive is damaged)");
    std::string key = e.name;
    if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0) key.resize(key.size() - 4);
    a.entries_[key] = std::move(bytes);
  }
  return a;
}

std::vector<std::string> Archive::names() const {
  std::vector<std::string> out;
  for (const auto& [k, v] : entries_) out.push_back(k);
  return out;
}

const std::string& Archive::raw(const std::string& name) const {
  const auto it = entries_.find(name);
  if (it == entries_.end()) throw Error(path_, "has no entry '" + name + "'");
  return it->second;
}

template <class T>
npy::Array<T> Archive::get(const std::string& name) const {
  const std::string& bytes = raw(name);
  npy::Array<T> a;
  try {
    npy::decode(bytes.data(), bytes.size(), "entry '" + name + "'", a);
  } catch (const Error& e) {
    throw Error(path_, e.what());
  }
  return a;
}

template npy::Array<float> Archive::get<float>(const std::string&) const;
template npy::Array<double> Archive::get<double>(const std::string&) const;
template npy::Array<std::int64_t> Archive::get<std::int64_t>(const std::string&) const;
template npy::Array<std::int32_t> Archive::get<std::int32_t>(const std::string&) const;
template npy::Array<std::uint8_t> Archive::get<std::uint8_t>(const std::string&) const;

void Writer::add_raw(const std::string& name, std::string npy_bytes) {
  for (auto& [n, b] : entries_)
    if (n == name) {
      b = std::move(npy_bytes);
      return;
    }
  entries_.emplace_back(name, std::move(npy_bytes));
}

std::string Writer::bytes() const {
  std::string out, cd;
  for (const auto& [name, data] : entries_) {
    const std::string fname = name + ".npy";
    const std::uint32_t crc = crc32(data.data(), data.size());
    const std::size_t offset = out.size();
    if (data.size() >= 0xFFFFFFFFu || offset >= 0xFFFFFFFFu)
      throw Error("npz writer: entry '" + name + "' is too large for a plain zip archive");
    auto header = [&](std::string& h, bool central) {
      put(h, central ? kCentral : kLocal, 4);
      if (central) put(h, 20, 2);  // version made by
      put(h, 20, 2);               // version needed
      put(h, 0, 2);                // flags
      put(h, 0, 2);                // stored
      put(h, 0, 2);                // time
      put(h, (1980 - 1980) << 9 | 1 << 5 | 1, 2);  // date 1980-01-01: deterministic bytes
      put(h, crc, 4);
      put(h, data.size(), 4);
      put(h, data.size(), 4);
      put(h, fname.size(), 2);
      put(h, 0, 2);  // extra
      if (central) {
        put(h, 0, 2);  // comment
        put(h, 0, 2);  // disk
        put(h, 0, 2);  // internal attributes
        put(h, 0, 4);  // external attributes
        put(h, offset, 4);
      }
      h += fname;
    };
    header(out, false);
    out += data;
    header(cd, true);
  }
  const std::size_t cd_off = out.size();
  out += cd;
  put(out, kEnd, 4);
  put(out, 0, 2);
  put(out, 0, 2);
  put(out, entries_.size(), 2);
  put(out, entries_.size(), 2);
  put(out, cd.size(), 4);
  put(out, cd_off, 4);
  put(out, 0, 2);
  return out;
}

void Writer::save(const std::string& path) const { files::write_atomic(path, bytes()); }

}  // namespace h3d::npz
