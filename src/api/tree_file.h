// Shared reading/writing of saved-tree files (kd-tree: src/api/tree_io.cpp; BVH: src/bvh/).
//
// Every saved tree starts with the same header, little endian:
//   offset 0   16 bytes  magic "boundtree-tree\0\0"
//   offset 16  u32       length L of the format name
//   offset 20  L bytes   format name: "boundtree-kdtree" or "boundtree-bvh" (no terminator)
//   then       u32       format version (kTreeFormatVersion when written)
//   then       u64       body length B in bytes: the rest of the file is exactly B bytes
//   then       u64       (version 2 on) body_checksum of the B body bytes, so that a damaged
//                        file is an Error rather than a tree with other boxes or splits
// followed by the kind's body, which both kinds frame alike (save_tree / load_tree below):
//   u64 num_triangles, the kind's own fields, the stats block,
//   u64 node count, the nodes as u32 words, u64 id count, the leaves' triangle ids (u32).
// Strings in bodies: u32 length + bytes. Stats blocks: the backend string, u32 count, then
// per value: name string, f64 value.
// Readers check magic, name, version (a newer version is refused with both numbers) and
// every length against the bytes left, so a truncated or foreign file is a clear Error.
#pragma once

#include <cstdint>
#include <cstring>
#include <fstream>

#include <sys/stat.h>
#include <string>
#include <type_traits>
#include <vector>

#include "boundtree/errors.h"
#include "boundtree/host_vector.h"
#include "boundtree/stats.h"
#include "boundtree/tree_io.h"

namespace boundtree {
namespace tree_file {

constexpr char kMagic[16] = {'b', 'o', 'u', 'n', 'd', 't', 'r', 'e', 'e', '-', 't', 'r', 'e', 'e', 0, 0};
constexpr const char* kKdTreeName = "boundtree-kdtree";
constexpr const char* kBvhName = "boundtree-bvh";

// 64-bit checksum of a file body: the body as little-endian u64 words (the last one padded
// with zeros), each xored in, multiplied by the FNV prime and folded (h ^= h >> 32, so that the
// high bits reach the low ones: a product alone carries only upward, and two flipped top bits
// would cancel), then the length. A word at a time: it runs at memory speed over gigabytes.
inline uint64_t body_checksum_step(uint64_t h, uint64_t w) {
  h = (h ^ w) * 1099511628211ull;
  return h ^ (h >> 32);
}
inline uint64_t body_checksum(const char* p, uint64_t n) {
  uint64_t h = 1469598103934665603ull;
  uint64_t i = 0;
  for (; i + 8 <= n; i += 8) {
    uint64_t w = 0;
    for (int k = 0; k < 8; ++k) w |= uint64_t(uint8_t(p[i + k])) << (8 * k);
    h = body_checksum_step(h, w);
  }
  uint64_t w = 0;
  for (int k = 0; i + k < n; ++k) w |= uint64_t(uint8_t(p[i + k])) << (8 * k);
  return body_checksum_step(body_checksum_step(h, w), n);
}

// Appends little-endian values to a byte buffer; header() then body; finish() writes the file.
class Writer {
 public:
  void u8(uint8_t v) { buf_.push_back(char(v)); }
  void u32(uint32_t v) { for (int i = 0; i < 4; ++i) buf_.push_back(char(uint8_t(v >> (8 * i)))); }
  void u64(uint64_t v) { for (int i = 0; i < 8; ++i) buf_.push_back(char(uint8_t(v >> (8 * i)))); }
  void f32(float v) { uint32_t u; std::memcpy(&u, &v, 4); u32(u); }
  void f64(double v) { uint64_t u; std::memcpy(&u, &v, 8); u64(u); }
  void str(const std::string& s) { u32(uint32_t(s.size())); buf_.insert(buf_.end(), s.begin(), s.end()); }
  void u32_array(const uint32_t* p, uint64_t n) {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    const char* b = reinterpret_cast<const char*>(p);
    buf_.insert(buf_.end(), b, b + 4 * n);
#else
    for (uint64_t i = 0; i < n; ++i) u32(p[i]);
#endif
  }
  void f32_array(const float* p, uint64_t n) {
    static_assert(sizeof(float) == 4, "float must be 32-bit");
    u32_array(reinterpret_cast<const uint32_t*>(p), n);
  }
  void stats(const Stats& s) {
    str(s.backend);
    u32(uint32_t(s.values.size()));
    for (auto& kv : s.values) { str(kv.first); f64(kv.second); }
  }
  // Writes header + body (everything appended so far) to `path`.
  void finish(const std::string& path, const char* format_name) const {
    std::vector<char> head(kMagic, kMagic + 16);
    Writer h;
    h.str(format_name);
    h.u32(kTreeFormatVersion);
    h.u64(buf_.size());
    h.u64(body_checksum(buf_.data(), buf_.size()));
    head.insert(head.end(), h.buf_.begin(), h.buf_.end());
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    if (!f) throw Error(path + ": cannot open for writing");
    f.write(head.data(), std::streamsize(head.size()));
    f.write(buf_.data(), std::streamsize(buf_.size()));
    f.close();
    if (!f) throw Error(path + ": write failed (disk full?)");
  }

 private:
  std::vector<char> buf_;
};

struct Header {
  std::string name;
  uint32_t version = 0;
  uint64_t body_bytes = 0;
};

// Reads a whole file; every read checks the bytes left and names the file and field.
class Reader {
 public:
  explicit Reader(const std::string& path) : path_(path) {
    // A directory opens as a stream of unbounded size, and a FIFO blocks: refuse both first.
    struct stat st;
    if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) throw Error(path + ": not a regular file");
    std::ifstream f(path, std::ios::binary | std::ios::ate);
    if (!f) throw Error(path + ": cannot open (no such file or not readable)");
    std::streamoff n = f.tellg();
    if (n < 0) throw Error(path + ": cannot read");
    data_.resize(size_t(n));
    f.seekg(0);
    if (n > 0 && !f.read(data_.data(), n)) throw Error(path + ": read failed");
  }
  const std::string& path() const { return path_; }
  uint64_t left() const { return data_.size() - pos_; }

  // Magic, name, version, body length. With `expected` set, also checks the name.
  Header header(const char* expected = nullptr) {
    if (data_.size() < 16 || std::memcmp(data_.data(), kMagic, 16) != 0)
      throw Error(path_ + ": not a boundtree tree file (bad magic)");
    pos_ = 16;
    Header h;
    uint32_t len = u32("format name length");
    if (len > 64) throw Error(path_ + ": not a boundtree tree file (format name length " + std::to_string(len) + ")");
    need(len, "format name");
    h.name.assign(data_.data() + pos_, len);
    pos_ += len;
    if (h.name != kKdTreeName && h.name != kBvhName)
      throw Error(path_ + ": unknown tree format '" + h.name + "'");
    h.version = u32("format version");
    if (h.version == 0) throw Error(path_ + ": invalid format version 0");
    if (h.version > kTreeFormatVersion)
      throw Error(path_ + ": written by a newer boundtree (format version " + std::to_string(h.version) +
                  "; this build reads up to version " + std::to_string(kTreeFormatVersion) + ")");
    h.body_bytes = u64("body length");
    const uint64_t checksum = h.version >= 2 ? u64("body checksum") : 0;
    if (h.body_bytes != left())
      throw Error(path_ + ": file is " + (h.body_bytes > left() ? "truncated" : "longer than its header says") +
                  " (header says " + std::to_string(h.body_bytes) + " body bytes, file has " + std::to_string(left()) + ")");
    if (expected && h.name != expected)
      throw Error(path_ + ": holds a '" + h.name + "', not a '" + expected + "'");
    if (h.version >= 2 && body_checksum(data_.data() + pos_, left()) != checksum)
      throw Error(path_ + ": damaged (the body's checksum does not match the header's)");
    return h;
  }

  uint8_t u8(const char* what) { need(1, what); return uint8_t(data_[pos_++]); }
  uint32_t u32(const char* what) {
    need(4, what);
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= uint32_t(uint8_t(data_[pos_ + i])) << (8 * i);
    pos_ += 4;
    return v;
  }
  uint64_t u64(const char* what) {
    need(8, what);
    uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= uint64_t(uint8_t(data_[pos_ + i])) << (8 * i);
    pos_ += 8;
    return v;
  }
  float f32(const char* what) { uint32_t u = u32(what); float f; std::memcpy(&f, &u, 4); return f; }
  double f64(const char* what) { uint64_t u = u64(what); double d; std::memcpy(&d, &u, 8); return d; }
  std::string str(const char* what) {
    uint32_t n = u32(what);
    need(n, what);
    std::string s(data_.data() + pos_, n);
    pos_ += n;
    return s;
  }
  // n u32 values into out (resized); checks the size against the bytes left first.
  template <class Vec>
  void u32_array(Vec& out, uint64_t n, const char* what) {
    if (n > left() / 4) throw Error(path_ + ": truncated or corrupt (" + what + ": " + std::to_string(n) +
                                    " entries, " + std::to_string(left()) + " bytes left)");
    out.resize(n);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    if (n) std::memcpy(out.data(), data_.data() + pos_, 4 * n);
    pos_ += 4 * n;
#else
    for (uint64_t i = 0; i < n; ++i) out[i] = u32(what);
#endif
  }
  Stats stats() {
    Stats s;
    s.backend = str("stats backend");
    uint32_t n = u32("stats count");
    if (uint64_t(n) * 12 > left()) throw Error(path_ + ": truncated or corrupt (stats count " + std::to_string(n) + ")");
    for (uint32_t i = 0; i < n; ++i) {
      std::string k = str("stats name");
      s.values.emplace_back(k, f64("stats value"));
    }
    return s;
  }
  // Call at the end of a body: trailing bytes mean the file is not what the header says.
  void expect_end() const {
    if (left() != 0) throw Error(path_ + ": corrupt (" + std::to_string(left()) + " unread bytes at the end)");
  }

 private:
  void need(uint64_t n, const char* what) const {
    if (n > left())
      throw Error(path_ + ": truncated or corrupt (reading " + what + ": need " + std::to_string(n) + " bytes, " +
                  std::to_string(left()) + " left)");
  }
  std::string path_;
  std::vector<char> data_;
  uint64_t pos_ = 0;
};

// Saves a tree as a `format_name` file: header, then the body frame of the file comment with
// the kind's own fields written by `fields(Writer&)`.
template <class Node, class Fields>
void save_tree(const std::string& path, const char* format_name, uint64_t num_triangles, const Stats& stats,
               const HostVector<Node>& nodes, const HostVector<uint32_t>& ids, Fields&& fields) {
  static_assert(sizeof(Node) % 4 == 0 && std::is_trivially_copyable<Node>::value, "nodes are u32 words");
  Writer w;
  w.u64(num_triangles);
  fields(w);
  w.stats(stats);
  w.u64(nodes.size());
  w.u32_array(reinterpret_cast<const uint32_t*>(nodes.data()), sizeof(Node) / 4 * nodes.size());
  w.u64(ids.size());
  w.u32_array(ids.data(), ids.size());
  w.finish(path, format_name);
}

// What a kind calls the fields of its arrays in load errors.
struct ArrayNames {
  const char* node_count;  // the u64 before the nodes
  const char* id_count;    // the u64 before the ids
  const char* ids;         // the ids
  // A node count past the bytes left reads "truncated or corrupt (<before>N<after>)".
  const char* too_many_before;
  const char* too_many_after;
};

// Loads what save_tree wrote, the kind's own fields through `fields(Reader&)`, and checks the
// lengths and that nothing follows; the kind then checks its nodes' structure.
template <class Node, class Fields>
void load_tree(const std::string& path, const char* format_name, const ArrayNames& names, uint64_t& num_triangles,
               Stats& stats, HostVector<Node>& nodes, HostVector<uint32_t>& ids, Fields&& fields) {
  static_assert(sizeof(Node) % 4 == 0 && std::is_trivially_copyable<Node>::value, "nodes are u32 words");
  Reader r(path);
  r.header(format_name);
  num_triangles = r.u64("num_triangles");
  fields(r);
  stats = r.stats();
  uint64_t nn = r.u64(names.node_count);
  if (nn > r.left() / sizeof(Node))
    throw Error(path + ": truncated or corrupt (" + names.too_many_before + std::to_string(nn) +
                names.too_many_after + ")");
  std::vector<uint32_t> words;
  r.u32_array(words, sizeof(Node) / 4 * nn, "nodes");
  nodes.resize(nn);
  if (nn) std::memcpy(nodes.data(), words.data(), sizeof(Node) * nn);
  uint64_t ni = r.u64(names.id_count);
  r.u32_array(ids, ni, names.ids);
  r.expect_end();
}

}  // namespace tree_file
}  // namespace boundtree
