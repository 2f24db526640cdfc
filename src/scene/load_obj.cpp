// Wavefront OBJ: `v` and `f` lines (v, v/vt, v//vn, v/vt/vn; negative indices are relative to
// the vertices read so far); polygons are fan-triangulated, every other line is ignored.
// Large files are cut into line-aligned chunks parsed in parallel; relative indices are
// fixed up once the vertex count before each chunk is known, so the result does not depend
// on the thread count.
#include <omp.h>

#include <vector>

#include "scene/parse_util.h"

namespace boundtree {
namespace scene_detail {
namespace {

struct ObjChunk {
  const char* begin;
  const char* end;
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  std::vector<uint32_t> fixups;  // positions in idx holding int32(local vertex position) to rebase
  uint64_t lines = 0;
  // First error of the chunk (line is local to the chunk).
  bool failed = false;
  uint64_t err_line = 0;
  std::string err;
};

void parse_chunk(ObjChunk& c) {
  const char* p = c.begin;
  const char* end = c.end;
  std::vector<int64_t> poly;
  uint64_t line = 0;
  while (p < end) {
    ++line;
    const char* le = line_end(p, end);
    const char* q = skip_spaces(p, le);
    if (q + 1 < le && (q[0] == 'v' || q[0] == 'f') && is_space(q[1])) {
      if (q[0] == 'v') {
        q += 2;
        for (int k = 0; k < 3; ++k) {
          q = skip_spaces(q, le);
          float x;
          const char* r = q < le ? parse_float(q, le, x) : nullptr;
          if (!r) {
            c.failed = true;
            c.err_line = line;
            c.err = q < le ? "bad number " + excerpt(q, le) + " in vertex" : "vertex has fewer than 3 coordinates";
            return;
          }
          c.verts.push_back(x);
          q = r;
        }
      } else {
        q += 2;
        poly.clear();
        const int64_t local_verts = int64_t(c.verts.size() / 3);
        while (true) {
          q = skip_spaces(q, le);
          if (q >= le) break;
          int64_t v;
          const char* r = parse_int(q, le, v, '/');
          if (!r || v == 0) {
            c.failed = true;
            c.err_line = line;
            c.err = !r ? "bad vertex index " + excerpt(q, le) + " in face"
                       : std::string("vertex index 0 in face (OBJ indices start at 1)");
            return;
          }
          poly.push_back(v);
          q = token_end(r, le);  // skip /vt/vn
        }
        if (poly.size() < 3) {
          c.failed = true;
          c.err_line = line;
          c.err = "face has " + std::to_string(poly.size()) + " vertices (at least 3 are needed)";
          return;
        }
        for (size_t k = 1; k + 1 < poly.size(); ++k) {
          const int64_t tri[3] = {poly[0], poly[k], poly[k + 1]};
          for (int64_t v : tri) {
            if (v > 0) {
              if (v > int64_t(UINT32_MAX)) {
                c.failed = true;
                c.err_line = line;
                c.err = "vertex index " + std::to_string(v) + " is too large";
                return;
              }
              c.idx.push_back(uint32_t(v - 1));
            } else {
              // Relative: -1 is the last vertex read so far.
              int64_t local = local_verts + v;
              if (local < INT32_MIN) local = INT32_MIN;
              c.fixups.push_back(uint32_t(c.idx.size()));
              c.idx.push_back(uint32_t(int32_t(local)));
            }
          }
        }
      }
    }
    p = le < end ? le + 1 : end;
  }
  c.lines = line;
}

// Line of the `f` record that produced triangle `tri` (error path only).
uint64_t line_of_triangle(const char* p, const char* end, uint64_t tri) {
  uint64_t line = 0, count = 0;
  while (p < end) {
    ++line;
    const char* le = line_end(p, end);
    const char* q = skip_spaces(p, le);
    if (q + 1 < le && q[0] == 'f' && is_space(q[1])) {
      uint64_t n = 0;
      q += 2;
      while ((q = skip_spaces(q, le)) < le) {
        ++n;
        q = token_end(q, le);
      }
      if (n >= 3) count += n - 2;
      if (count > tri) return line;
    }
    p = le < end ? le + 1 : end;
  }
  return line;
}

}  // namespace

Mesh load_obj(const std::string& path, const char* data, size_t size) {
  const char* end = data + size;
  int nchunks = size < (1u << 20) ? 1 : omp_get_max_threads() * 4;
  std::vector<ObjChunk> chunks(static_cast<size_t>(nchunks));
  const char* at = data;
  for (int i = 0; i < nchunks; ++i) {
    chunks[i].begin = at;
    const char* cut = i + 1 == nchunks ? end : data + size * uint64_t(i + 1) / uint64_t(nchunks);
    if (cut < at) cut = at;
    if (cut < end) cut = line_end(cut, end);
    if (cut < end) ++cut;  // past the newline
    chunks[i].end = cut;
    at = cut;
  }
#pragma omp parallel for schedule(dynamic, 1)
  for (int i = 0; i < nchunks; ++i) parse_chunk(chunks[i]);

  uint64_t line_base = 0, nv = 0, ni = 0;
  for (auto& c : chunks) {
    if (c.failed) fail_line(path, line_base + c.err_line, c.err);
    line_base += c.lines;
    nv += c.verts.size() / 3;
    ni += c.idx.size();
  }
  if (nv > UINT32_MAX) fail(path, "more than 2^32 vertices");

  Mesh mesh;
  mesh.vertices.resize(nv * 3);
  mesh.indices.resize(ni);
  std::vector<uint64_t> vbase(chunks.size()), ibase(chunks.size());
  for (size_t i = 0, v = 0, k = 0; i < chunks.size(); ++i) {
    vbase[i] = v;
    ibase[i] = k;
    v += chunks[i].verts.size() / 3;
    k += chunks[i].idx.size();
  }
  // Out-of-range triangles found per chunk; the smallest triangle id is reported.
  std::vector<int64_t> bad(chunks.size(), -1);
#pragma omp parallel for schedule(dynamic, 1)
  for (int i = 0; i < nchunks; ++i) {
    ObjChunk& c = chunks[i];
    std::copy(c.verts.begin(), c.verts.end(), mesh.vertices.begin() + int64_t(vbase[i] * 3));
    for (uint32_t pos : c.fixups) c.idx[pos] = uint32_t(int64_t(vbase[i]) + int64_t(int32_t(c.idx[pos])));
    // A rebased relative index below 0 wraps to a huge value and fails the same check.
    uint32_t* out = mesh.indices.data() + ibase[i];
    for (size_t k = 0; k < c.idx.size(); ++k) {
      out[k] = c.idx[k];
      if (c.idx[k] >= nv && bad[i] < 0) bad[i] = int64_t((ibase[i] + k) / 3);
    }
    std::vector<float>().swap(c.verts);
    std::vector<uint32_t>().swap(c.idx);
  }
  for (size_t i = 0; i < chunks.size(); ++i) {
    if (bad[i] >= 0) {
      uint64_t t = uint64_t(bad[i]);
      fail_line(path, line_of_triangle(data, end, t),
                "face refers to a vertex that does not exist (file has " + std::to_string(nv) + " vertices)");
    }
  }
  return mesh;
}

}  // namespace scene_detail
}  // namespace boundtree
