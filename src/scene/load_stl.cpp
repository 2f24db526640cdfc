// STL: binary (recognised by its size, 84 + 50 n bytes, even when the header starts with
// "solid") and ASCII. STL stores each triangle's corners separately; vertices are merged by
// their exact bit pattern so the mesh comes out indexed.
#include <cstring>
#include <vector>

#include "scene/parse_util.h"

namespace boundtree {
namespace scene_detail {
namespace {

// Open-addressing hash from a vertex's 3 coordinate bit patterns to its index.
class VertexDedup {
 public:
  explicit VertexDedup(uint64_t expected, Mesh& mesh) : mesh_(mesh) {
    uint64_t cap = 16;
    while (cap < expected * 2) cap <<= 1;
    slots_.assign(cap, UINT32_MAX);
    mesh_.vertices.reserve(expected * 3 / 4);
  }
  uint32_t get(const float* v) {
    uint32_t b[3];
    std::memcpy(b, v, 12);
    uint64_t h = hash(b);
    uint64_t mask = slots_.size() - 1;
    for (uint64_t s = h & mask;; s = (s + 1) & mask) {
      uint32_t id = slots_[s];
      if (id == UINT32_MAX) {
        id = uint32_t(mesh_.vertices.size() / 3);
        slots_[s] = id;
        mesh_.vertices.insert(mesh_.vertices.end(), v, v + 3);
        if (++count_ * 2 > slots_.size()) grow();
        return id;
      }
      if (std::memcmp(&mesh_.vertices[3 * uint64_t(id)], b, 12) == 0) return id;
    }
  }

 private:
  // splitmix64-style finalizer: every input bit reaches the low bits used as the slot.
  static uint64_t hash(const uint32_t* b) {
    uint64_t h = (uint64_t(b[0]) << 32 | b[1]) ^ (uint64_t(b[2]) * 0x9E3779B97F4A7C15ull);
    h ^= h >> 30;
    h *= 0xBF58476D1CE4E5B9ull;
    h ^= h >> 27;
    h *= 0x94D049BB133111EBull;
    return h ^ (h >> 31);
  }
  void grow() {
    std::vector<uint32_t> old;
    old.swap(slots_);
    slots_.assign(old.size() * 2, UINT32_MAX);
    uint64_t mask = slots_.size() - 1;
    for (uint32_t id : old) {
      if (id == UINT32_MAX) continue;
      uint32_t b[3];
      std::memcpy(b, &mesh_.vertices[3 * uint64_t(id)], 12);
      uint64_t h = hash(b);
      uint64_t s = h & mask;
      while (slots_[s] != UINT32_MAX) s = (s + 1) & mask;
      slots_[s] = id;
    }
  }
  Mesh& mesh_;
  std::vector<uint32_t> slots_;
  uint64_t count_ = 0;
};

Mesh load_binary(const std::string& path, const char* data, size_t size, uint64_t n) {
  Mesh mesh;
  VertexDedup dedup(n * 3 / 5 + 16, mesh);
  mesh.indices.resize(n * 3);
  for (uint64_t t = 0; t < n; ++t) {
    const char* rec = data + 84 + 50 * t + 12;  // skip the normal
    for (int k = 0; k < 3; ++k) {
      float v[3];
      std::memcpy(v, rec + 12 * k, 12);  // STL is little-endian, as is every supported host
      mesh.indices[3 * t + k] = dedup.get(v);
    }
  }
  (void)path;
  (void)size;
  return mesh;
}

bool word_is(const char* p, const char* e, const char* w) {
  size_t n = std::strlen(w);
  return size_t(e - p) == n && std::memcmp(p, w, n) == 0;
}

Mesh load_ascii(const std::string& path, const char* data, size_t size) {
  Mesh mesh;
  VertexDedup dedup(size / 200 + 16, mesh);
  const char* p = data;
  const char* end = data + size;
  uint64_t line = 0, loop_line = 0;
  bool in_loop = false, seen_solid = false;
  std::vector<uint32_t> poly;
  while (p < end) {
    ++line;
    const char* le = line_end(p, end);
    const char* q = skip_spaces(p, le);
    const char* te = token_end(q, le);
    if (q == te) {
    } else if (word_is(q, te, "vertex")) {
      if (!in_loop) fail_line(path, line, "vertex outside 'outer loop'");
      float v[3];
      q = te;
      for (int a = 0; a < 3; ++a) {
        q = skip_spaces(q, le);
        const char* r = q < le ? parse_float(q, le, v[a]) : nullptr;
        if (!r) fail_line(path, line, q < le ? "bad number " + excerpt(q, le) + " in vertex" : "vertex has fewer than 3 coordinates");
        q = r;
      }
      poly.push_back(dedup.get(v));
    } else if (word_is(q, te, "outer")) {
      in_loop = true;
      loop_line = line;
      poly.clear();
    } else if (word_is(q, te, "endloop")) {
      if (!in_loop) fail_line(path, line, "'endloop' without 'outer loop'");
      if (poly.size() < 3)
        fail_line(path, loop_line, "facet has " + std::to_string(poly.size()) + " vertices (at least 3 are needed)");
      fan(mesh.indices, poly.data(), poly.size());
      in_loop = false;
    } else if (word_is(q, te, "solid")) {
      seen_solid = true;
    } else if (word_is(q, te, "facet") || word_is(q, te, "endfacet") || word_is(q, te, "endsolid")) {
    } else {
      fail_line(path, line, "unexpected " + excerpt(q, le) + " in ASCII STL");
    }
    p = le < end ? le + 1 : end;
  }
  if (!seen_solid) fail(path, "not an ASCII STL file (no 'solid' line)");
  if (in_loop) fail_line(path, line, "ASCII STL ends inside a facet");
  return mesh;
}

}  // namespace

Mesh load_stl(const std::string& path, const char* data, size_t size) {
  if (size >= 84) {
    uint32_t n;
    std::memcpy(&n, data + 80, 4);
    if (84 + 50 * uint64_t(n) == size) return load_binary(path, data, size, n);
  }
  const char* q = skip_spaces(data, data + size);
  while (q < data + size && is_ws(*q)) ++q;
  if (size_t(data + size - q) >= 5 && std::memcmp(q, "solid", 5) == 0) {
    // A binary file whose header starts with "solid" but whose size does not match is most
    // likely truncated: say so rather than failing as ASCII on binary bytes.
    const char* probe_end = data + (size < 512 ? size : 512);
    bool binary_bytes = false;
    for (const char* c = data; c < probe_end; ++c)
      if (*c == '\0') binary_bytes = true;
    if (!binary_bytes) return load_ascii(path, data, size);
  }
  if (size < 84) fail(path, "truncated binary STL: " + std::to_string(size) + " bytes, less than the 84-byte header");
  uint32_t n;
  std::memcpy(&n, data + 80, 4);
  uint64_t want = 84 + 50 * uint64_t(n);
  if (size < want)
    fail_offset(path, size,
                "truncated binary STL: header says " + std::to_string(n) + " triangles (" + std::to_string(want) +
                    " bytes) but the file ends after " + std::to_string(size) + " bytes");
  // Longer than announced: some exporters append data; read the announced triangles.
  return load_binary(path, data, size, n);
}

}  // namespace scene_detail
}  // namespace boundtree
