// OFF (and COFF / NOFF / CNOFF / STOFF): header, counts, one vertex per line (x y z, then
// optional normals / colours), one face per line (n i1 .. in, then an optional colour).
// '#' comments and blank lines are allowed anywhere; polygons are fan-triangulated.
#include <vector>

#include "scene/parse_util.h"

namespace boundtree {
namespace scene_detail {

Mesh load_off(const std::string& path, const char* data, size_t size) {
  const char* end = data + size;
  TextCursor c{data, end, 1};
  c.skip(true);
  const char* te = token_end(c.p, end);
  std::string head(c.p, te);
  if (head.size() < 3 || head.compare(head.size() - 3, 3, "OFF") != 0)
    fail_line(path, c.line, "not an OFF file (expected an 'OFF' header, got " + excerpt(c.p, end) + ")");
  std::string prefix = head.substr(0, head.size() - 3);
  for (char ch : prefix) {
    if (ch == '4' || ch == 'n')
      fail_line(path, c.line, "'" + head + "': only 3-dimensional OFF files are supported");
    if (ch != 'S' && ch != 'T' && ch != 'C' && ch != 'N')
      fail_line(path, c.line, "unknown OFF header '" + head + "'");
  }
  c.p = te;
  {
    const char* q = skip_spaces(c.p, end);
    if (size_t(end - q) >= 6 && std::string(q, token_end(q, end)) == "BINARY")
      fail_line(path, c.line, "binary OFF files are not supported");
  }

  auto read_int = [&](const char* what) {
    c.skip(true);
    if (c.p >= end) fail_line(path, c.line, std::string("OFF file ends before the ") + what);
    int64_t v;
    const char* r = parse_int(c.p, end, v);
    if (!r) fail_line(path, c.line, std::string("bad ") + what + " " + excerpt(c.p, end));
    c.p = r;
    return v;
  };
  int64_t nv = read_int("vertex count"), nf = read_int("face count");
  if (nv < 0 || nf < 0) fail_line(path, c.line, "negative vertex or face count");
  if (nv > int64_t(UINT32_MAX)) fail_line(path, c.line, "more than 2^32 vertices");
  {
    // The edge count is optional in practice; it must sit on the counts line if present.
    const char* q = skip_spaces(c.p, end);
    int64_t ne;
    if (q < end && *q != '\n' && *q != '#') {
      const char* r = parse_int(q, end, ne);
      if (!r) fail_line(path, c.line, "bad edge count " + excerpt(q, end));
      c.p = r;
    }
  }

  {
    // Every vertex line holds at least three one-character numbers, two separators and a line
    // end, every face line at least its vertex count and a line end. Counts the file cannot
    // hold are an error before the arrays are sized from them, where those would be large;
    // otherwise the parse reads on to where the file ends, and its error says there.
    const long double need = (long double)nv * 6 + (long double)nf * 2 - 1;
    if (need > (long double)(end - c.p) && ((long double)nv + (long double)nf) * 12 > (long double)(64ull << 20))
      fail_line(path, c.line, "OFF header declares " + std::to_string(nv) + " vertices and " + std::to_string(nf) +
                                  " faces, more than the file's " + std::to_string(end - c.p) + " remaining bytes hold");
  }
  Mesh mesh;
  mesh.vertices.resize(uint64_t(nv) * 3);
  for (int64_t i = 0; i < nv; ++i) {
    c.skip(true);
    if (c.p >= end) fail_line(path, c.line, "OFF file ends after " + std::to_string(i) + " of " + std::to_string(nv) + " vertices");
    const char* le = line_end(c.p, end);
    const char* q = c.p;
    for (int a = 0; a < 3; ++a) {
      q = skip_spaces(q, le);
      float x;
      const char* r = q < le && *q != '#' ? parse_float(q, le, x) : nullptr;
      if (!r)
        fail_line(path, c.line, q < le && *q != '#' ? "bad number " + excerpt(q, le) + " in vertex " + std::to_string(i)
                                                    : "vertex " + std::to_string(i) + " has fewer than 3 coordinates");
      mesh.vertices[3 * uint64_t(i) + a] = x;
      q = r;
    }
    c.p = le;  // normals, colours, texture coordinates: ignored
  }
  std::vector<int64_t> poly;
  mesh.indices.reserve(uint64_t(nf) * 3);
  for (int64_t f = 0; f < nf; ++f) {
    c.skip(true);
    if (c.p >= end) fail_line(path, c.line, "OFF file ends after " + std::to_string(f) + " of " + std::to_string(nf) + " faces");
    const char* le = line_end(c.p, end);
    int64_t n;
    const char* q = parse_int(c.p, le, n);
    if (!q || n < 0) fail_line(path, c.line, "bad vertex count " + excerpt(c.p, le) + " in face " + std::to_string(f));
    if (n < 3) fail_line(path, c.line, "face " + std::to_string(f) + " has " + std::to_string(n) + " vertices (at least 3 are needed)");
    poly.resize(size_t(n));
    for (int64_t k = 0; k < n; ++k) {
      q = skip_spaces(q, le);
      const char* r = q < le && *q != '#' ? parse_int(q, le, poly[size_t(k)]) : nullptr;
      if (!r)
        fail_line(path, c.line, q < le && *q != '#' ? "bad vertex index " + excerpt(q, le) + " in face " + std::to_string(f)
                                                    : "face " + std::to_string(f) + " lists fewer than " + std::to_string(n) + " vertices");
      if (poly[size_t(k)] < 0 || poly[size_t(k)] >= nv)
        fail_line(path, c.line, "face " + std::to_string(f) + " has vertex index " + std::to_string(poly[size_t(k)]) +
                                    " out of range (file has " + std::to_string(nv) + " vertices)");
      q = r;
    }
    fan(mesh.indices, poly.data(), poly.size());
    c.p = le;  // colour: ignored
  }
  return mesh;
}

}  // namespace scene_detail
}  // namespace boundtree
