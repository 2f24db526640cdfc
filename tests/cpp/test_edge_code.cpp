// Edge codes of clipped triangles (paper Sec. 3.4): decode(encode(clip)) == clip, bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <vector>
#include <cmath>
#include <random>

#include "core/clip.h"
#include "core/tri_box_overlap.h"
#include "core/triangle.h"

using namespace boundtree;

namespace {

bool same_bits(const Vec3& a, const Vec3& b) { return std::memcmp(&a, &b, sizeof(Vec3)) == 0; }

bool inside(const Vec3& p, const Aabb& b) {
  return p.x >= b.lo.x && p.x <= b.hi.x && p.y >= b.lo.y && p.y <= b.hi.y && p.z >= b.lo.z && p.z <= b.hi.z;
}

// The AABB of triangle ∩ box by Sutherland–Hodgman in long double, unrounded: an oracle of
// higher precision than the builder's double clipping. Empty when the triangle misses.
struct WideBox {
  long double lo[3], hi[3];
  bool empty;
};
WideBox long_double_clip(const Vec3 tv[3], const Aabb& box) {
  std::vector<std::array<long double, 3>> poly(3), next;
  for (int i = 0; i < 3; ++i)
    for (int a = 0; a < 3; ++a) poly[i][a] = tv[i][a];
  for (int a = 0; a < 3; ++a)
    for (int side = 0; side < 2; ++side) {
      long double c = side ? box.hi[a] : box.lo[a];
      next.clear();
      for (size_t i = 0; i < poly.size(); ++i) {
        const auto& P = poly[i];
        const auto& Q = poly[(i + 1) % poly.size()];
        bool inP = side ? P[a] <= c : P[a] >= c, inQ = side ? Q[a] <= c : Q[a] >= c;
        if (inP) next.push_back(P);
        if (inP != inQ) {
          long double t = (c - P[a]) / (Q[a] - P[a]);
          std::array<long double, 3> X;
          for (int k = 0; k < 3; ++k) X[k] = t == 1 ? Q[k] : P[k] + t * (Q[k] - P[k]);
          X[a] = c;
          next.push_back(X);
        }
      }
      poly.swap(next);
    }
  WideBox w{{0, 0, 0}, {0, 0, 0}, poly.empty()};
  for (int a = 0; a < 3 && !w.empty; ++a) {
    w.lo[a] = w.hi[a] = poly[0][a];
    for (const auto& P : poly) { w.lo[a] = std::min(w.lo[a], P[a]); w.hi[a] = std::max(w.hi[a], P[a]); }
  }
  return w;
}

struct Checker {
  int sizes[10] = {0};
  int clips = 0, grown = 0;
  // Clips ref at (axis, s), checks both halves; returns them.
  void clip_and_check(const Vec3 tv[3], const KdRef& r, int axis, float s, KdRef& left, KdRef& right) {
    ClipPolygon poly;
    decode_polygon(tv, r.box, r.code, poly);
    clip_ref(tv, r, axis, s, left, right);
    for (int side = 0; side < 2; ++side) {
      Aabb box = r.box;
      if (side == 0) box.hi[axis] = s; else box.lo[axis] = s;
      ClipPolygon half;
      clip_polygon_half(tv, poly, axis, s, side == 0, box, half);
      // Empty only when float clipping rounds the half away (its box then comes from the
      // outward double clip alone); never a single edge.
      ASSERT_TRUE(half.n == 0 || half.n >= 2) << half.n;
      ASSERT_LE(half.n, 9);
      sizes[half.n]++;
      // Labels unique.
      for (int i = 0; i < half.n; ++i)
        for (int j = i + 1; j < half.n; ++j) ASSERT_NE(half.label[i], half.label[j]);
      for (int i = 0; i < half.n; ++i) ASSERT_TRUE(inside(half.v[i], box));
      const KdRef& out = side == 0 ? left : right;
      ASSERT_EQ(out.tri, r.tri);
      ASSERT_EQ(out.code, encode_labels(half.label, half.n));
      // The kept box: inside the half's box, around the float polygon...
      for (int a = 0; a < 3; ++a) ASSERT_TRUE(out.box.lo[a] >= box.lo[a] && out.box.hi[a] <= box.hi[a]);
      Aabb aabb = polygon_bounds(half);
      // clip_ref keeps no vertex arrays: its box is, bit for bit, the one from the whole polygon.
      const Aabb whole = clipped_half_box(tv, aabb, box, axis, s);
      ASSERT_EQ(std::memcmp(&whole, &out.box, sizeof(Aabb)), 0);
      for (int i = 0; i < half.n; ++i) ASSERT_TRUE(inside(half.v[i], out.box));
      if (std::memcmp(&aabb, &out.box, sizeof(Aabb)) != 0) ++grown;
      // ...and around the exact polygon, to double precision (2^-40 of the coordinates'
      // magnitude: a million times finer than the half float ulp that rounding to nearest
      // would lose).
      WideBox exact = long_double_clip(tv, box);
      for (int a = 0; a < 3 && !exact.empty; ++a) {
        long double mag = 0;
        for (int i = 0; i < 3; ++i) mag = std::max(mag, std::fabs((long double)tv[i][a]));
        const long double tol = std::ldexp(mag, -40);
        ASSERT_TRUE(exact.lo[a] >= out.box.lo[a] - tol && exact.hi[a] <= out.box.hi[a] + tol)
            << "axis " << a << ": exact [" << double(exact.lo[a]) << ", " << double(exact.hi[a]) << "] box ["
            << out.box.lo[a] << ", " << out.box.hi[a] << "]";
      }
      // Decoding against the kept box gives the clipping output bit for bit.
      ClipPolygon back;
      decode_polygon(tv, out.box, out.code, back);
      ASSERT_EQ(back.n, half.n);
      for (int i = 0; i < half.n; ++i) {
        ASSERT_EQ(back.label[i], half.label[i]);
        ASSERT_TRUE(same_bits(back.v[i], half.v[i])) << "vertex " << i << " of a " << half.n << "-gon";
      }
    }
    ++clips;
  }
};

KdRef initial_ref(const Vec3 tv[3]) {
  Aabb b = Aabb::empty();
  for (int i = 0; i < 3; ++i) b.grow(tv[i]);
  return KdRef{b, 0, triangle_code()};
}

// Clips the triangle successively by the six faces of `box` where they straddle.
void clip_to_box(Checker& ck, const Vec3 tv[3], const Aabb& box) {
  KdRef r = initial_ref(tv);
  for (int f = 0; f < 6; ++f) {
    int k = f >> 1;
    float s = (f & 1) ? box.hi[k] : box.lo[k];
    if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
    KdRef l, rr;
    ck.clip_and_check(tv, r, k, s, l, rr);
    if (::testing::Test::HasFatalFailure()) return;
    r = (f & 1) ? l : rr;  // keep the part inside the box
  }
}

// A triangle in a plane through the unit cube's centre, near the (1,1,1) normal, sized so
// that its edges and the cube's faces cut each other: gives every polygon size 3..9.
void ring_triangle(std::mt19937& rng, Vec3 tv[3]) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Vec3 c{0.5f, 0.5f, 0.5f};
  Vec3 nrm = normalize(Vec3{1 + 0.3f * u(rng), 1 + 0.3f * u(rng), 1 + 0.3f * u(rng)});
  Vec3 a = normalize(cross(nrm, Vec3{0, 0, 1})), b = cross(nrm, a);
  float rad = 0.75f + 0.3f * u(rng), ph = 3.14159f * u(rng);
  for (int i = 0; i < 3; ++i) {
    float t = ph + float(i) * 2.0944f;
    tv[i] = c + a * (rad * std::cos(t)) + b * (rad * std::sin(t));
  }
}

}  // namespace

TEST(EdgeCode, LabelRoundTripAndBitBudget) {
  uint8_t nine[9] = {0, 6, 2, 7, 4, 1, 8, 3, 5};
  uint32_t code = encode_labels(nine, 9);
  uint8_t back[9];
  ASSERT_EQ(decode_labels(code, back), 9);
  EXPECT_EQ(back[0], 8);
  EXPECT_EQ(code >> 28, 8u);
  // Cycle preserved.
  for (int j = 0; j < 9; ++j) EXPECT_EQ(back[j], nine[(6 + j) % 9]);
  // Without label 8, a cycle starting with 4 is rotated.
  uint8_t four[4] = {4, 6, 1, 7};
  code = encode_labels(four, 4);
  EXPECT_NE(code >> 28, 8u);
  ASSERT_EQ(decode_labels(code, back), 4);
  EXPECT_EQ(back[0], 6);
  EXPECT_EQ(back[3], 4);
  // Triangle code.
  ASSERT_EQ(decode_labels(triangle_code(), back), 3);
  EXPECT_EQ(back[0], 8);
  EXPECT_EQ(back[1], 6);
  EXPECT_EQ(back[2], 7);
}

TEST(EdgeCode, RandomClipsRoundTripExactly) {
  std::mt19937 rng(1234);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Checker ck;
  for (int it = 0; it < 20000; ++it) {
    Vec3 tv[3];
    for (int i = 0; i < 3; ++i) tv[i] = {u(rng), u(rng), u(rng)};
    if (triangle_is_degenerate(tv[0], tv[1], tv[2])) continue;
    float h = 0.05f + 0.6f * (u(rng) + 1.f) * 0.5f;
    Vec3 c = (tv[0] + tv[1] + tv[2]) * (1.f / 3.f);
    Aabb box{{c.x - h * (1.1f + u(rng)), c.y - h * (1.1f + u(rng)), c.z - h * (1.1f + u(rng))},
             {c.x + h * (1.1f + u(rng)), c.y + h * (1.1f + u(rng)), c.z + h * (1.1f + u(rng))}};
    clip_to_box(ck, tv, box);
    if (HasFatalFailure()) return;
    Vec3 rt[3];
    ring_triangle(rng, rt);
    clip_to_box(ck, rt, Aabb{{0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}});
    if (HasFatalFailure()) return;
    // Random split sequences following random sides.
    KdRef r = initial_ref(tv);
    for (int d = 0; d < 8; ++d) {
      int k = int(rng() % 3);
      if (!(r.box.lo[k] < r.box.hi[k])) continue;
      float t = (u(rng) + 1.f) * 0.5f;
      float s = r.box.lo[k] + t * (r.box.hi[k] - r.box.lo[k]);
      if (rng() % 4 == 0) s = tv[rng() % 3][k];  // touch a vertex exactly
      if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
      KdRef l, rr;
      ck.clip_and_check(tv, r, k, s, l, rr);
      if (HasFatalFailure()) return;
      r = (rng() & 1) ? l : rr;
    }
  }
  for (int n = 3; n <= 9; ++n) EXPECT_GT(ck.sizes[n], 0) << n << "-gons never produced";
  EXPECT_GT(ck.clips, 10000);
}

TEST(EdgeCode, AxisAlignedAndInFaceTriangles) {
  std::mt19937 rng(99);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Checker ck;
  for (int it = 0; it < 5000; ++it) {
    Vec3 tv[3];
    int flat = int(rng() % 3);
    float z = u(rng);
    for (int i = 0; i < 3; ++i) {
      tv[i] = {u(rng), u(rng), u(rng)};
      tv[i][flat] = z;  // triangle in an axis-aligned plane
    }
    if (triangle_is_degenerate(tv[0], tv[1], tv[2])) continue;
    Aabb box{{-0.4f, -0.4f, -0.4f}, {0.4f, 0.4f, 0.4f}};
    box.lo[flat] = z;  // the triangle lies in a face of the box
    if (rng() & 1) box.hi[flat] = z;  // zero-thickness box
    clip_to_box(ck, tv, box);
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(ck.clips, 1000);
}

TEST(EdgeCode, NineGonFits32Bits) {
  std::mt19937 rng(7);
  Checker ck;
  uint32_t nine_code = 0;
  for (int i = 0; i < 2000; ++i) {
    Vec3 tv[3];
    ring_triangle(rng, tv);
    KdRef r = initial_ref(tv);
    for (int f = 0; f < 6; ++f) {
      int k = f >> 1;
      float s = (f & 1) ? 1.f : 0.f;
      if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
      KdRef l, rr;
      ck.clip_and_check(tv, r, k, s, l, rr);
      if (HasFatalFailure()) return;
      r = (f & 1) ? l : rr;
    }
    if ((r.code & 15u) == 9u) nine_code = r.code;
  }
  ASSERT_GT(ck.sizes[9], 0);
  // 9 labels: label 8 in bits [31:28], eight 3-bit labels, count 9: exactly 32 bits.
  uint8_t l[9];
  ASSERT_EQ(decode_labels(nine_code, l), 9);
  EXPECT_EQ(nine_code >> 28, 8u);
  EXPECT_EQ(encode_labels(l, 9), nine_code);
}

// A nearly flat triangle (one vertex an ulp above the others in z) cut at y = 0.3: the low
// half's true z extent is 0.3 ulp, which its float vertices round away. Its box must keep
// that extent, or a later cut at z = 1 would send the ref to the low side only and lose the
// part of the triangle above it (the cruiser's unreferenced slivers).
TEST(EdgeCode, SubUlpSliverKeepsItsExtent) {
  const float z1 = std::nextafter(1.f, 2.f);
  Vec3 tv[3] = {{0.f, 0.f, 1.f}, {1.f, 0.f, 1.f}, {0.f, 1.f, z1}};
  Checker ck;
  KdRef r = initial_ref(tv), low, high;
  ck.clip_and_check(tv, r, 1, 0.3f, low, high);
  ASSERT_FALSE(HasFatalFailure());
  ClipPolygon poly;
  decode_polygon(tv, low.box, low.code, poly);
  EXPECT_EQ(polygon_bounds(poly).hi.z, 1.f);  // the float polygon is flat...
  EXPECT_EQ(low.box.hi.z, z1);                // ...its box is not
  EXPECT_EQ(low.box.lo.z, 1.f);
  EXPECT_EQ(high.box.hi.z, z1);
  EXPECT_GT(ck.grown, 0);
}

// The outward box of a clip is exact where nothing was interpolated: a triangle inside the
// box keeps its own AABB, and one cut only by planes keeps the planes' values.
TEST(EdgeCode, OutwardBoxKeepsExactCoordinates) {
  Vec3 tv[3] = {{0.1f, 0.2f, 0.3f}, {0.9f, 0.25f, 0.35f}, {0.4f, 0.8f, 0.7f}};
  Aabb all{{0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}};
  Aabb b = clipped_box_outward(tv, all);
  Aabb t = Aabb::empty();
  for (auto& v : tv) t.grow(v);
  EXPECT_EQ(std::memcmp(&b, &t, sizeof(Aabb)), 0);
  Aabb cut = all;
  cut.hi.x = 0.5f;
  b = clipped_box_outward(tv, cut);
  EXPECT_EQ(b.hi.x, 0.5f);
  EXPECT_EQ(b.lo.x, 0.1f);
  EXPECT_TRUE(clipped_box_outward(tv, Aabb{{2.f, 2.f, 2.f}, {3.f, 3.f, 3.f}}).is_empty());
}

// The triangle-box test that drops references in the kd builders (and judges them in the
// invariant checker) against an independent oracle: the long double clip above is empty
// exactly when the triangle misses the closed box.
namespace {
bool clip_overlaps(const Vec3 tv[3], const Aabb& box) { return !long_double_clip(tv, box).empty; }
bool sat_overlaps(const Vec3 tv[3], const Aabb& box) {
  double c[3], h[3];
  for (int a = 0; a < 3; ++a) {
    c[a] = 0.5 * (double(box.lo[a]) + double(box.hi[a]));
    h[a] = 0.5 * (double(box.hi[a]) - double(box.lo[a]));
  }
  return tri_box_overlap(tv[0], tv[1], tv[2], c, h);
}
}  // namespace

TEST(TriBoxOverlap, AgreesWithExactClippingOnRandomPairs) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  int hits = 0, box_only = 0;  // box_only: the boxes overlap, the triangle misses (the SAT's real work)
  for (int it = 0; it < 50000; ++it) {
    const float s = 0.02f + 0.5f * u(rng);
    const Vec3 p{u(rng), u(rng), u(rng)};
    Vec3 tv[3];
    for (auto& v : tv) v = Vec3{p.x + s * (u(rng) - 0.5f), p.y + s * (u(rng) - 0.5f), p.z + s * (u(rng) - 0.5f)};
    Aabb box = Aabb::empty();
    box.grow(Vec3{u(rng), u(rng), u(rng)});
    box.grow(Vec3{u(rng), u(rng), u(rng)});
    Aabb tb = Aabb::empty();
    for (auto& v : tv) tb.grow(v);
    const bool want = clip_overlaps(tv, box);
    ASSERT_EQ(sat_overlaps(tv, box), want) << "pair " << it;
    ASSERT_EQ(tri_touches_cell(tv[0], tv[1], tv[2], box), want) << "pair " << it;
    hits += want;
    box_only += !want && tb.lo.x <= box.hi.x && tb.hi.x >= box.lo.x && tb.lo.y <= box.hi.y && tb.hi.y >= box.lo.y &&
                tb.lo.z <= box.hi.z && tb.hi.z >= box.lo.z;
  }
  EXPECT_GT(hits, 3000);
  EXPECT_GT(box_only, 500);  // the separating axes beyond the box's own were exercised
}

// Touching counts as overlap: a vertex, an edge or the whole triangle on a face, in the plane
// of a face outside it, and the same shapes moved off the box by one float ulp (a miss).
TEST(TriBoxOverlap, TouchingIsOverlapAndOneUlpAwayIsNot) {
  const Aabb box{{0.25f, 0.25f, 0.25f}, {0.75f, 0.75f, 0.75f}};
  const float out = std::nextafter(0.75f, 1.f);
  struct Case { const char* what; Vec3 tv[3]; bool overlap; };
  const Case cases[] = {
      {"vertex on the +x face", {{0.75f, 0.5f, 0.5f}, {1.f, 0.4f, 0.5f}, {1.f, 0.6f, 0.6f}}, true},
      {"vertex one ulp past it", {{out, 0.5f, 0.5f}, {1.f, 0.4f, 0.5f}, {1.f, 0.6f, 0.6f}}, false},
      {"edge along the +x face", {{0.75f, 0.3f, 0.5f}, {0.75f, 0.7f, 0.5f}, {1.f, 0.5f, 0.5f}}, true},
      {"in the +x face's plane, across it", {{0.75f, 0.f, 0.f}, {0.75f, 1.f, 0.f}, {0.75f, 0.5f, 1.f}}, true},
      {"in that plane one ulp out", {{out, 0.f, 0.f}, {out, 1.f, 0.f}, {out, 0.5f, 1.f}}, false},
      {"vertex on the corner", {{0.75f, 0.75f, 0.75f}, {1.f, 0.75f, 1.f}, {1.f, 1.f, 0.75f}}, true},
      // Boxes overlapping, triangle in the plane x+y+z = 2.25 whose centroid is the box's
      // corner (0.75, 0.75, 0.75): it touches the box at that one interior point; 1/2^20
      // farther out along (1, 1, 1) it misses, which only the cross-product axes can tell.
      {"interior point on the corner", {{1.25f, 0.5f, 0.5f}, {0.5f, 1.25f, 0.5f}, {0.5f, 0.5f, 1.25f}}, true},
      {"that plane just past the corner", {{1.25f + 0x1p-20f, 0.5f + 0x1p-20f, 0.5f + 0x1p-20f},
                                           {0.5f + 0x1p-20f, 1.25f + 0x1p-20f, 0.5f + 0x1p-20f},
                                           {0.5f + 0x1p-20f, 0.5f + 0x1p-20f, 1.25f + 0x1p-20f}}, false},
  };
  for (const Case& k : cases) {
    EXPECT_EQ(clip_overlaps(k.tv, box), k.overlap) << k.what << " (oracle)";
    EXPECT_EQ(sat_overlaps(k.tv, box), k.overlap) << k.what;
    if (k.overlap) EXPECT_TRUE(tri_touches_cell(k.tv[0], k.tv[1], k.tv[2], box)) << k.what;
  }
}
