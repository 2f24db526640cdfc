// Rendering: render_kdtree / render_bvh / render_bruteforce -> (uint8 H x W x 3, stats dict).
#include "bindings.h"

#include "boundtree/bvh.h"
#include "boundtree/errors.h"
#include "boundtree/kdtree.h"
#include "boundtree/render.h"

namespace boundtree::py {

namespace {

Vec3 vec3_from(nb::handle h, const char* what) {
  std::vector<float> v;
  try {
    v = nb::cast<std::vector<float>>(h);
  } catch (const std::exception&) {
    throw Error(std::string(what) + " must be a sequence of 3 numbers");
  }
  if (v.size() != 3) throw Error(std::string(what) + " must have 3 components, got " + std::to_string(v.size()));
  return {v[0], v[1], v[2]};
}

uint32_t size_from(nb::handle h, const char* what) {
  int64_t v = nb::cast<int64_t>(h);
  if (v < 0 || v > int64_t(1) << 31) throw Error(std::string(what) + " must be in 1..16384, got " + std::to_string(v));
  return uint32_t(v);
}

// Options: width, height, camera (None or dict eye/target/up/fov_deg), lights (count, or a
// list of (x, y, z) / (x, y, z, intensity)), ao_samples, ao_radius, ambient, shadow_offset,
// background (r, g, b in [0, 1]), color_mode ('height' | 'gray' | 'prim'), up ('auto' | 'x' |
// 'y' | 'z'), device.
RenderOptions render_options(const nb::dict& kw) {
  RenderOptions o;
  for (auto [k, v] : kw) {
    std::string key = nb::cast<std::string>(k);
    if (key == "width") o.width = size_from(v, "width");
    else if (key == "height") o.height = size_from(v, "height");
    else if (key == "camera") {
      if (v.is_none()) { o.auto_camera = true; continue; }
      if (!nb::isinstance<nb::dict>(v)) throw Error("camera must be None or a dict with eye, target, up, fov_deg");
      nb::dict cd = nb::borrow<nb::dict>(v);
      o.auto_camera = false;
      for (auto [ck, cv] : cd) {
        std::string c = nb::cast<std::string>(ck);
        if (c == "eye") o.camera.eye = vec3_from(cv, "camera eye");
        else if (c == "target") o.camera.target = vec3_from(cv, "camera target");
        else if (c == "up") o.camera.up = vec3_from(cv, "camera up");
        else if (c == "fov_deg" || c == "fov") o.camera.fov_deg = nb::cast<float>(cv);
        else throw Error("unknown camera key '" + c + "' (use eye, target, up, fov_deg)");
      }
      if (!cd.contains("eye") || !cd.contains("target"))
        throw Error("camera needs at least 'eye' and 'target'");
    } else if (key == "lights") {
      if (nb::isinstance<nb::int_>(v)) {
        int64_t n = nb::cast<int64_t>(v);
        if (n < 0 || n > 64) throw Error("lights must be a count in 0..64 or a list of positions, got " + std::to_string(n));
        o.lights = uint32_t(n);
      } else {
        o.light_positions.clear();
        for (nb::handle item : nb::borrow<nb::sequence>(v)) {
          std::vector<float> p = nb::cast<std::vector<float>>(item);
          if (p.size() != 3 && p.size() != 4) throw Error("each light must be (x, y, z) or (x, y, z, intensity)");
          PointLight l;
          l.position = {p[0], p[1], p[2]};
          l.intensity = p.size() == 4 ? p[3] : 1.0f;
          o.light_positions.push_back(l);
        }
        o.lights = uint32_t(o.light_positions.size());
        if (o.light_positions.empty()) o.lights = 0;
      }
    } else if (key == "ao_samples" || key == "ambient_occlusion_samples") {
      int64_t n = nb::cast<int64_t>(v);
      if (n < 0 || n > 1024) throw Error("ao_samples must be in 0..1024, got " + std::to_string(n));
      o.ambient_occlusion_samples = uint32_t(n);
    } else if (key == "ao_radius") o.ao_radius = nb::cast<float>(v);
    else if (key == "ambient") o.ambient = nb::cast<float>(v);
    else if (key == "shadow_offset") o.shadow_offset = nb::cast<float>(v);
    else if (key == "background") o.background = vec3_from(v, "background");
    else if (key == "color_mode") {
      std::string m = nb::cast<std::string>(v);
      if (m == "height") o.color_mode = ColorMode::Height;
      else if (m == "gray" || m == "grey") o.color_mode = ColorMode::Gray;
      else if (m == "prim" || m == "triangle") o.color_mode = ColorMode::Prim;
      else throw Error("unknown color_mode '" + m + "' (use height, gray or prim)");
    } else if (key == "up") {
      std::string u = v.is_none() ? "auto" : nb::cast<std::string>(v);
      if (u == "auto") o.up_axis = -1;
      else if (u == "x") o.up_axis = 0;
      else if (u == "y") o.up_axis = 1;
      else if (u == "z") o.up_axis = 2;
      else throw Error("up must be 'auto', 'x', 'y' or 'z', got '" + u + "'");
    } else if (key == "device") o.device = parse_device(nb::cast<std::string>(v));
    else throw Error("unknown render option '" + key + "'");
  }
  return o;
}

nb::tuple image_to_numpy(Image&& img) {
  size_t h = img.height, w = img.width;
  Stats s = img.stats;
  auto a = to_numpy(std::move(img.rgb), {h, w, 3});
  return nb::make_tuple(a, stats_to_dict(s));
}

}  // namespace

void bind_render(nb::module_& m) {
  m.def("render_kdtree", [](const KdTree& t, const Vertices& v, const Indices& i, const nb::dict& kw) {
    RenderOptions o = render_options(kw);
    Image img;
    {
      nb::gil_scoped_release nogil;
      img = render_kdtree(t, mesh_view(v, i), o);
    }
    return image_to_numpy(std::move(img));
  });
  m.def("render_bvh", [](const Bvh& t, const Vertices& v, const Indices& i, const nb::dict& kw) {
    RenderOptions o = render_options(kw);
    Image img;
    {
      nb::gil_scoped_release nogil;
      img = render_bvh(t, mesh_view(v, i), o);
    }
    return image_to_numpy(std::move(img));
  });
  m.def("render_bruteforce", [](const Vertices& v, const Indices& i, const nb::dict& kw) {
    RenderOptions o = render_options(kw);
    Image img;
    {
      nb::gil_scoped_release nogil;
      img = render_bruteforce(mesh_view(v, i), o);
    }
    return image_to_numpy(std::move(img));
  });
  m.def("auto_camera", [](std::vector<float> lo, std::vector<float> hi, uint32_t w, uint32_t h, int up_axis) {
    if (lo.size() != 3 || hi.size() != 3) throw Error("bounds must be two 3-vectors");
    Camera c = auto_camera(Aabb{{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}}, w, h, up_axis);
    nb::dict d;
    d["eye"] = nb::make_tuple(c.eye.x, c.eye.y, c.eye.z);
    d["target"] = nb::make_tuple(c.target.x, c.target.y, c.target.z);
    d["up"] = nb::make_tuple(c.up.x, c.up.y, c.up.z);
    d["fov_deg"] = c.fov_deg;
    return d;
  }, nb::arg("lo"), nb::arg("hi"), nb::arg("width"), nb::arg("height"), nb::arg("up_axis") = -1);
}

}  // namespace boundtree::py
