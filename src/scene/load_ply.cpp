// PLY: ascii, binary_little_endian and binary_big_endian; any scalar property types.
// Vertices: x/y/z among any other properties. Faces: the list 'vertex_indices' (or
// 'vertex_index'), fan-triangulated. 'tristrips': lists of indices with -1 restarts, strip
// triangles alternating orientation (degenerate strip triangles are kept; validation counts
// them). Every other element is skipped, binary ones by their computed sizes.
#include <algorithm>
#include <cstring>
#include <vector>

#include "scene/parse_util.h"

namespace boundtree {
namespace scene_detail {
namespace {

enum class PlyType { I8, U8, I16, U16, I32, U32, F32, F64, Invalid };

int type_size(PlyType t) {
  switch (t) {
    case PlyType::I8: case PlyType::U8: return 1;
    case PlyType::I16: case PlyType::U16: return 2;
    case PlyType::I32: case PlyType::U32: case PlyType::F32: return 4;
    case PlyType::F64: return 8;
    default: return 0;
  }
}

PlyType parse_type(const std::string& s) {
  if (s == "char" || s == "int8") return PlyType::I8;
  if (s == "uchar" || s == "uint8") return PlyType::U8;
  if (s == "short" || s == "int16") return PlyType::I16;
  if (s == "ushort" || s == "uint16") return PlyType::U16;
  if (s == "int" || s == "int32") return PlyType::I32;
  if (s == "uint" || s == "uint32") return PlyType::U32;
  if (s == "float" || s == "float32") return PlyType::F32;
  if (s == "double" || s == "float64") return PlyType::F64;
  return PlyType::Invalid;
}

struct PlyProp {
  std::string name;
  bool list = false;
  PlyType count_type = PlyType::Invalid, type = PlyType::Invalid;
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProp> props;
};

enum class Format { Ascii, LE, BE };

// Reads one binary scalar; `swap` when the file's byte order differs from the host's.
template <class T>
inline T load_raw(const char* p, bool swap) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, p, sizeof(T));
  if (swap)
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  T v;
  std::memcpy(&v, b, sizeof(T));
  return v;
}

inline double read_binary(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::I8: return double(int8_t(*p));
    case PlyType::U8: return double(uint8_t(*p));
    case PlyType::I16: return double(load_raw<int16_t>(p, swap));
    case PlyType::U16: return double(load_raw<uint16_t>(p, swap));
    case PlyType::I32: return double(load_raw<int32_t>(p, swap));
    case PlyType::U32: return double(load_raw<uint32_t>(p, swap));
    case PlyType::F32: return double(load_raw<float>(p, swap));
    case PlyType::F64: return load_raw<double>(p, swap);
    default: return 0;
  }
}

inline int64_t read_binary_int(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::I8: return int8_t(*p);
    case PlyType::U8: return uint8_t(*p);
    case PlyType::I16: return load_raw<int16_t>(p, swap);
    case PlyType::U16: return load_raw<uint16_t>(p, swap);
    case PlyType::I32: return load_raw<int32_t>(p, swap);
    case PlyType::U32: return load_raw<uint32_t>(p, swap);
    default: {
      double d = read_binary(p, t, swap);
      return d == d ? int64_t(d) : -1;
    }
  }
}

bool host_is_big_endian() {
  const uint16_t one = 1;
  unsigned char b;
  std::memcpy(&b, &one, 1);
  return b == 0;
}

struct PlyParser {
  const std::string& path;
  const char* data;
  const char* end;
  Format format = Format::Ascii;
  std::vector<PlyElement> elements;
  const char* body = nullptr;
  uint64_t body_line = 0;  // line number where an ascii body starts
  Mesh mesh;
  uint64_t num_vertices = 0;
  bool have_vertices = false;

  void parse_header() {
    const char* p = data;
    uint64_t line = 0;
    bool first = true, have_format = false;
    while (true) {
      if (p >= end) fail_line(path, line, "PLY header has no 'end_header'");
      ++line;
      const char* le = line_end(p, end);
      const char* lend = le;
      if (lend > p && lend[-1] == '\r') --lend;
      std::vector<std::string> tok;
      for (const char* q = skip_spaces(p, lend); q < lend; q = skip_spaces(q, lend)) {
        const char* e = token_end(q, lend);
        while (e > q && e[-1] == '\r') --e;
        tok.emplace_back(q, e);
        q = token_end(q, lend);
      }
      const char* next = le < end ? le + 1 : end;
      if (le == end && !(tok.size() == 1 && tok[0] == "end_header"))
        fail_line(path, line, "PLY header ends before 'end_header'");
      if (first) {
        if (tok.size() != 1 || tok[0] != "ply") fail_line(path, line, "not a PLY file (no 'ply' magic line)");
        first = false;
      } else if (tok.empty() || tok[0] == "comment" || tok[0] == "obj_info") {
      } else if (tok[0] == "format") {
        if (tok.size() < 2) fail_line(path, line, "bad format line");
        if (tok[1] == "ascii") format = Format::Ascii;
        else if (tok[1] == "binary_little_endian") format = Format::LE;
        else if (tok[1] == "binary_big_endian") format = Format::BE;
        else fail_line(path, line, "unknown PLY format '" + tok[1] + "'");
        have_format = true;
      } else if (tok[0] == "element") {
        int64_t count = -1;
        if (tok.size() != 3 || !parse_int(tok[2].data(), tok[2].data() + tok[2].size(), count) || count < 0)
          fail_line(path, line, "bad element line (expected 'element NAME COUNT')");
        PlyElement el;
        el.name = tok[1];
        el.count = uint64_t(count);
        elements.push_back(el);
      } else if (tok[0] == "property") {
        if (elements.empty()) fail_line(path, line, "property before any element");
        PlyProp pr;
        if (tok.size() == 5 && tok[1] == "list") {
          pr.list = true;
          pr.count_type = parse_type(tok[2]);
          pr.type = parse_type(tok[3]);
          pr.name = tok[4];
          if (pr.count_type == PlyType::Invalid || pr.type == PlyType::Invalid ||
              pr.count_type == PlyType::F32 || pr.count_type == PlyType::F64)
            fail_line(path, line, "bad list property types '" + tok[2] + " " + tok[3] + "'");
        } else if (tok.size() == 3) {
          pr.type = parse_type(tok[1]);
          pr.name = tok[2];
          if (pr.type == PlyType::Invalid) fail_line(path, line, "unknown property type '" + tok[1] + "'");
        } else {
          fail_line(path, line, "bad property line");
        }
        elements.back().props.push_back(pr);
      } else if (tok[0] == "end_header") {
        if (!have_format) fail_line(path, line, "PLY header has no format line");
        body = next;
        body_line = line + 1;
        return;
      } else {
        fail_line(path, line, "unknown PLY header line '" + tok[0] + "'");
      }
      p = next;
    }
  }

  // Index of the face's index-list property, or -1.
  static int face_list(const PlyElement& el) {
    for (size_t i = 0; i < el.props.size(); ++i)
      if (el.props[i].list && (el.props[i].name == "vertex_indices" || el.props[i].name == "vertex_index"))
        return int(i);
    return -1;
  }
  static int first_list(const PlyElement& el) {
    int f = face_list(el);
    if (f >= 0) return f;
    for (size_t i = 0; i < el.props.size(); ++i)
      if (el.props[i].list) return int(i);
    return -1;
  }

  // The fewest bytes a body holding the header's records can have (binary: the scalars and
  // list counts; ascii: a character and a separator per value). A header that declares more
  // than the file holds is refused here, before the arrays are sized from its counts, when
  // those arrays would be large (billions of records in a short file would be an allocation
  // of their declared size); otherwise the parse reads on to the record where the file ends,
  // and its error names that record.
  void check_body_size() const {
    const uint64_t have = uint64_t(end - body);
    long double need = 0, records = 0;
    for (const auto& el : elements) {
      uint64_t per = 0;
      for (const auto& pr : el.props)
        per += format == Format::Ascii ? 2u : uint64_t(type_size(pr.list ? pr.count_type : pr.type));
      need += (long double)el.count * (long double)per;
      records += (long double)el.count;
    }
    if (format == Format::Ascii && need > 0) need -= 1;  // the last value needs no separator
    if (need > (long double)have && records * 12 > (long double)(64ull << 20))
      fail(path, std::string("truncated ") + (format == Format::Ascii ? "ascii" : "binary") +
                     " PLY: its header declares records of at least " +
                     std::to_string((unsigned long long)std::min<long double>(need, 1e19L)) +
                     " bytes, but the body has " + std::to_string(have));
  }

  void setup() {
    for (auto& el : elements) {
      if (el.name == "vertex") {
        int found = 0;
        for (auto& pr : el.props)
          if (!pr.list && (pr.name == "x" || pr.name == "y" || pr.name == "z")) ++found;
        if (found != 3) fail(path, "PLY vertex element lacks scalar x, y and z properties");
        if (el.count > UINT32_MAX) fail(path, "more than 2^32 vertices");
        num_vertices = el.count;
        have_vertices = true;
      } else if (el.name == "face" && face_list(el) < 0) {
        fail(path, "PLY face element has no list property 'vertex_indices' or 'vertex_index'");
      } else if (el.name == "tristrips" && first_list(el) < 0) {
        fail(path, "PLY tristrips element has no list property");
      }
    }
    if (!have_vertices) fail(path, "PLY file has no vertex element");
    check_body_size();
    mesh.vertices.resize(num_vertices * 3);
  }

  // Emits one polygon (face) or strip; `where` describes the record for errors.
  template <class Where>
  void emit(const PlyElement& el, uint64_t rec, const int64_t* idx, size_t n, Where&& where) {
    bool strip = el.name == "tristrips";
    for (size_t k = 0; k < n; ++k) {
      if (strip && idx[k] == -1) continue;
      if (idx[k] < 0 || uint64_t(idx[k]) >= num_vertices)
        where(el.name + " " + std::to_string(rec) + " has vertex index " + std::to_string(idx[k]) +
              " out of range (file has " + std::to_string(num_vertices) + " vertices)");
    }
    if (!strip) {
      if (n < 3)
        where("face " + std::to_string(rec) + " has " + std::to_string(n) + " vertices (at least 3 are needed)");
      fan(mesh.indices, idx, n);
      return;
    }
    size_t start = 0;
    while (start < n) {
      size_t stop = start;
      while (stop < n && idx[stop] != -1) ++stop;
      for (size_t j = start + 2; j < stop; ++j) {
        bool odd = ((j - start) & 1) != 0;  // triangle j - start - 2 is odd: flip to keep orientation
        uint32_t a = uint32_t(idx[j - 2]), b = uint32_t(idx[j - 1]), c = uint32_t(idx[j]);
        if (odd) std::swap(a, b);
        mesh.indices.push_back(a);
        mesh.indices.push_back(b);
        mesh.indices.push_back(c);
      }
      start = stop + 1;
    }
  }

  void parse_binary() {
    const bool swap = (format == Format::BE) != host_is_big_endian();
    const char* p = body;
    std::vector<int64_t> idx;
    auto need = [&](size_t bytes, const PlyElement& el, uint64_t rec) {
      if (size_t(end - p) < bytes)
        fail_offset(path, uint64_t(p - data),
                    "truncated binary PLY: " + el.name + " " + std::to_string(rec) + " of " +
                        std::to_string(el.count) + " ends past the end of the file");
    };
    // Steps over record `rec` of an element whose records vary in size (it has lists):
    // lists are skipped; scalars too, except x/y/z when `out` (the vertex array) is given.
    auto walk_record = [&](const PlyElement& el, uint64_t rec, float* out) {
      for (auto& pr : el.props) {
        if (pr.list) {
          need(size_t(type_size(pr.count_type)), el, rec);
          int64_t n = read_binary_int(p, pr.count_type, swap);
          p += type_size(pr.count_type);
          if (n < 0) fail_offset(path, uint64_t(p - data), "negative list length");
          need(size_t(n) * size_t(type_size(pr.type)), el, rec);
          p += size_t(n) * size_t(type_size(pr.type));
        } else {
          need(size_t(type_size(pr.type)), el, rec);
          int a = !out ? -1 : pr.name == "x" ? 0 : pr.name == "y" ? 1 : pr.name == "z" ? 2 : -1;
          if (a >= 0) out[3 * rec + a] = float(read_binary(p, pr.type, swap));
          p += type_size(pr.type);
        }
      }
    };
    for (const PlyElement& el : elements) {
      bool all_scalar = true;
      size_t stride = 0;
      for (auto& pr : el.props) {
        all_scalar &= !pr.list;
        stride += size_t(type_size(pr.type));
      }
      if (el.name == "vertex") {
        int offs[3] = {-1, -1, -1};
        PlyType types[3] = {};
        size_t off = 0;
        for (auto& pr : el.props) {
          int a = pr.name == "x" ? 0 : pr.name == "y" ? 1 : pr.name == "z" ? 2 : -1;
          if (a >= 0 && !pr.list) {
            offs[a] = int(off);
            types[a] = pr.type;
          }
          off += size_t(type_size(pr.type));
        }
        float* out = mesh.vertices.data();
        if (all_scalar) {
          if (uint64_t(end - p) / (stride ? stride : 1) < el.count) {
            uint64_t whole = uint64_t(end - p) / stride;
            p += whole * stride;
            need(stride, el, whole);
          }
          const bool fast = !swap && types[0] == PlyType::F32 && types[1] == PlyType::F32 && types[2] == PlyType::F32;
          for (uint64_t i = 0; i < el.count; ++i, p += stride)
            for (int a = 0; a < 3; ++a)
              out[3 * i + a] = fast ? load_raw<float>(p + offs[a], false) : float(read_binary(p + offs[a], types[a], swap));
        } else {
          for (uint64_t i = 0; i < el.count; ++i) walk_record(el, i, out);
        }
      } else if (el.name == "face" || el.name == "tristrips") {
        const int li = el.name == "face" ? face_list(el) : first_list(el);
        if (el.name == "face") mesh.indices.reserve(mesh.indices.size() + el.count * 3);
        for (uint64_t i = 0; i < el.count; ++i) {
          const char* rec_start = p;
          for (size_t pi = 0; pi < el.props.size(); ++pi) {
            const PlyProp& pr = el.props[pi];
            const int ts = type_size(pr.type);
            if (!pr.list) {
              need(size_t(ts), el, i);
              p += ts;
              continue;
            }
            need(size_t(type_size(pr.count_type)), el, i);
            int64_t n = read_binary_int(p, pr.count_type, swap);
            p += type_size(pr.count_type);
            if (n < 0) fail_offset(path, uint64_t(p - data), "negative list length in " + el.name + " " + std::to_string(i));
            need(size_t(n) * size_t(ts), el, i);
            if (int(pi) == li) {
              idx.resize(size_t(n));
              for (int64_t k = 0; k < n; ++k) idx[size_t(k)] = read_binary_int(p + k * ts, pr.type, swap);
              emit(el, i, idx.data(), idx.size(),
                   [&](const std::string& why) { fail_offset(path, uint64_t(rec_start - data), why); });
            }
            p += size_t(n) * size_t(ts);
          }
        }
      } else if (all_scalar) {
        if (stride && uint64_t(end - p) / stride < el.count) {
          uint64_t whole = uint64_t(end - p) / stride;
          p += whole * stride;
          need(stride, el, whole);
        }
        p += el.count * stride;
      } else {
        for (uint64_t i = 0; i < el.count; ++i) walk_record(el, i, nullptr);
      }
    }
  }

  void parse_ascii() {
    TextCursor c{body, end, body_line};
    std::vector<int64_t> idx;
    auto token = [&](const PlyElement& el, uint64_t rec) {
      c.skip(false);
      if (c.p >= end)
        fail_line(path, c.line,
                  "PLY ends early: " + el.name + " " + std::to_string(rec) + " of " + std::to_string(el.count) +
                      " is incomplete");
    };
    auto bad = [&](const char* what) { fail_line(path, c.line, std::string("bad ") + what + " " + excerpt(c.p, end)); };
    auto read_int = [&](const PlyElement& el, uint64_t rec, PlyType t) {
      token(el, rec);
      int64_t v;
      const char* r = parse_int(c.p, end, v);
      if (!r) {
        // Tolerate integer-valued floats ("3.0") written for integer properties.
        float f;
        r = parse_float(c.p, end, f);
        if (!r || f != float(int64_t(f))) bad(t == PlyType::F32 || t == PlyType::F64 ? "number" : "integer");
        v = int64_t(f);
      }
      c.p = r;
      return v;
    };
    for (const PlyElement& el : elements) {
      const bool is_vertex = el.name == "vertex";
      const bool is_face = el.name == "face" || el.name == "tristrips";
      const int li = !is_face ? -1 : el.name == "face" ? face_list(el) : first_list(el);
      float* out = mesh.vertices.data();
      for (uint64_t i = 0; i < el.count; ++i) {
        uint64_t rec_line = 0;
        for (size_t pi = 0; pi < el.props.size(); ++pi) {
          const PlyProp& pr = el.props[pi];
          if (pr.list) {
            int64_t n = read_int(el, i, pr.count_type);
            if (pi == 0) rec_line = c.line;
            if (n < 0) fail_line(path, c.line, "negative list length");
            idx.resize(size_t(n));
            const bool float_list = int(pi) != li && (pr.type == PlyType::F32 || pr.type == PlyType::F64);
            for (int64_t k = 0; k < n; ++k) {
              if (float_list) {  // e.g. texture coordinates: checked, not kept
                token(el, i);
                float f;
                const char* r = parse_float(c.p, end, f);
                if (!r) bad("number");
                c.p = r;
              } else {
                idx[size_t(k)] = read_int(el, i, pr.type);
              }
            }
            if (int(pi) == li)
              emit(el, i, idx.data(), idx.size(),
                   [&](const std::string& why) { fail_line(path, rec_line ? rec_line : c.line, why); });
            continue;
          }
          token(el, i);
          if (pi == 0) rec_line = c.line;
          int a = !is_vertex ? -1 : pr.name == "x" ? 0 : pr.name == "y" ? 1 : pr.name == "z" ? 2 : -1;
          float f;
          const char* r = parse_float(c.p, end, f);
          if (!r) bad("number");
          if (a >= 0) out[3 * i + a] = f;
          c.p = r;
        }
      }
    }
  }
};

}  // namespace

Mesh load_ply(const std::string& path, const char* data, size_t size) {
  PlyParser ps{path, data, data + size};
  ps.parse_header();
  ps.setup();
  if (ps.format == Format::Ascii)
    ps.parse_ascii();
  else
    ps.parse_binary();
  return std::move(ps.mesh);
}

}  // namespace scene_detail
}  // namespace boundtree
