// Build statistics: an ordered list of named numbers plus the backend name.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace boundtree {

struct Stats {
  std::string backend;
  std::vector<std::pair<std::string, double>> values;  // in insertion order

  void set(const std::string& name, double v) {
    for (auto& kv : values)
      if (kv.first == name) { kv.second = v; return; }
    values.emplace_back(name, v);
  }
  void add(const std::string& name, double v) { set(name, get(name) + v); }
  double get(const std::string& name, double fallback = 0.0) const {
    for (auto& kv : values)
      if (kv.first == name) return kv.second;
    return fallback;
  }
  bool has(const std::string& name) const {
    for (auto& kv : values)
      if (kv.first == name) return true;
    return false;
  }
};

}  // namespace boundtree
