// A registry that builds objects by name from the config (detectron2 style), without static-initialiser
// tricks: each layer owns one function that adds its built-ins explicitly (e.g. ModelRegistry() in
// models/model_registry.cc), so nothing is dropped by the static-library linker.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "core/error.h"

namespace rayfusion {

class Config;

// Factories take the config and any extra arguments the layer needs (e.g. the dataset split).
template <typename Product, typename... Args>
class Registry {
 public:
  using Factory = std::function<Product(const Config&, Args...)>;

  explicit Registry(std::string what) : what_(std::move(what)) {}

  void Add(const std::string& name, const std::string& description, Factory factory) {
    RAYFUSION_CHECK(!entries_.count(name), what_, " '", name, "' registered twice");
    entries_[name] = Item{description, std::move(factory)};
  }

  bool Contains(const std::string& name) const { return entries_.count(name) > 0; }

  // Builds `name`; an unknown name is an error that lists the known ones.
  Product Build(const std::string& name, const Config& cfg, Args... args) const {
    auto it = entries_.find(name);
    if (it == entries_.end()) {
      Fail("unknown ", what_, " '", name, "'; known: ", KnownList());
    }
    return it->second.factory(cfg, args...);
  }

  std::vector<std::string> Names() const {
    std::vector<std::string> names;
    for (const auto& [name, _] : entries_) names.push_back(name);
    return names;
  }

  const std::string& Description(const std::string& name) const { return entries_.at(name).description; }

  std::string KnownList() const {
    std::string list;
    for (const auto& [name, _] : entries_) list += (list.empty() ? "" : ", ") + name;
    return list;
  }

 private:
  struct Item {
    std::string description;
    Factory factory;
  };
  std::string what_;
  std::map<std::string, Item> entries_;
};

}  // namespace rayfusion
