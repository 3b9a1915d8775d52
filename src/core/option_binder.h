// Options bound once (COLMAP's option manager): each options struct lists its config keys in one binding
// function, and the field's initialiser is the key's only default.
//
//   struct ClipOptions {
//     int64_t length = 3;
//     void Bind(OptionBinder& b) { b.Int("data.clip.length", &length, "frames per training clip (T)", 1, 1000); }
//   };
//
// The same function serves two modes:
// - declare, OptionBinder(&tree): each bound key is added to `tree` with the field's current value as its
//   default, its doc (stating the unit) and its range or choices. The config tree (config/config_tree.h) is
//   declared so from default-constructed structs, layer by layer.
// - read, OptionBinder(cfg): each field is set from `cfg`'s value, checked against the binding's type, range
//   and choices (errors name the key and where its value came from). ReadOptions<T>(cfg) is T as `cfg` says.
//
// A key that several structs read is documented by one binding (its owner, declared first in the tree) and
// bound with key and field only by the others. A key bound twice in one tree must agree in type and default,
// so that two copies of a default cannot drift; a second binding with a doc is an error too.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "core/config.h"

namespace rayfusion {

// The upper bound of a count or size that has no natural one.
constexpr double kUnbounded = 1e12;

class OptionBinder {
 public:
  // Declare mode: keys are added to `tree` (which must outlive the binder).
  explicit OptionBinder(Config* tree);
  // Read mode: fields are set from `cfg` (which must outlive the binder).
  explicit OptionBinder(const Config& cfg);

  bool declaring() const { return tree_ != nullptr; }
  // The config read from, or the tree declared into: for messages that name a value and its source.
  const Config& config() const { return tree_ != nullptr ? *tree_ : *cfg_; }

  // Documented bindings. Numbers take an inclusive range [lo, hi] (each element of a list, too).
  void Bool(const std::string& key, bool* field, const std::string& doc);
  template <typename I>
  void Int(const std::string& key, I* field, const std::string& doc, double lo, double hi) {
    static_assert(std::is_integral_v<I> && !std::is_same_v<I, bool>, "Int binds an integer field");
    *field = static_cast<I>(BindInt(key, static_cast<int64_t>(*field), Spec{doc, lo, hi, {}}));
  }
  void Real(const std::string& key, double* field, const std::string& doc, double lo, double hi);
  void Str(const std::string& key, std::string* field, const std::string& doc);
  // A string that must be one of `choices`.
  void Choice(const std::string& key, std::string* field, const std::string& doc, std::vector<std::string> choices);
  // An enum (or any comparable value) stored in the config as one of the names of `names`.
  template <typename E>
  void Enum(const std::string& key, E* field, const std::string& doc, const std::vector<std::pair<std::string, E>>& names) {
    std::vector<std::string> choices;
    const std::string* current = nullptr;
    for (const auto& [name, value] : names) {
      choices.push_back(name);
      if (current == nullptr && value == *field) current = &name;
    }
    if (current == nullptr) ThrowUnnamedEnum(key);
    const std::string chosen = BindChoice(key, *current, Spec{doc, std::nullopt, std::nullopt, std::move(choices)});
    for (const auto& [name, value] : names)
      if (name == chosen) *field = value;
  }
  void Ints(const std::string& key, std::vector<int64_t>* field, const std::string& doc, double lo, double hi);
  void Reals(const std::string& key, std::vector<double>* field, const std::string& doc, double lo, double hi);
  void Strs(const std::string& key, std::vector<std::string>* field, const std::string& doc);

  // A key another struct documents, bound before this one in the tree: key and field only, same type and
  // default (its doc, range and choices are the owner's; the config checked the value against them).
  void Bool(const std::string& key, bool* field);
  template <typename I>
  void Int(const std::string& key, I* field) {
    static_assert(std::is_integral_v<I> && !std::is_same_v<I, bool>, "Int binds an integer field");
    *field = static_cast<I>(BindInt(key, static_cast<int64_t>(*field), Spec{}));
  }
  void Real(const std::string& key, double* field);
  void Str(const std::string& key, std::string* field);

 private:
  struct Spec {
    std::string doc;  // empty: a key documented by another binding
    std::optional<double> lo, hi;
    std::vector<std::string> choices;
  };
  // Declare mode: declares `value` under `key` (or checks it against an earlier binding); read mode: checks
  // the config's value against the binding. Returns the value the field takes.
  const ConfigValue& Bind(const std::string& key, ConfigValue value, const Spec& spec);
  int64_t BindInt(const std::string& key, int64_t value, const Spec& spec);
  std::string BindChoice(const std::string& key, const std::string& value, const Spec& spec);
  [[noreturn]] static void ThrowUnnamedEnum(const std::string& key);

  Config* tree_ = nullptr;
  const Config* cfg_ = nullptr;
};

// The options struct T as `cfg` says: default-constructed, then its Bind in read mode.
template <typename T>
T ReadOptions(const Config& cfg) {
  T options;
  OptionBinder binder(cfg);
  options.Bind(binder);
  return options;
}

// Declares T's keys, with a default-constructed T's values as their defaults.
template <typename T>
void DeclareOptions(OptionBinder& binder) {
  T options;
  options.Bind(binder);
}

}  // namespace rayfusion
