// The configuration tree: one commented tree of defaults, YAML files that override it (with `_base_`
// inheritance) and `key.sub=value` command-line overrides, in that order. The tree of defaults is declared
// by the options structs' bindings (core/option_binder.h) and assembled in config/config_tree.h
// (DefaultConfig, LoadConfig): each option has its key, default, unit, range and doc in one place.
//
// Every leaf has a type, a default, a doc string stating its unit, and optionally a range or a set of
// choices. Unknown keys, wrong types and out-of-range values are errors that name the key and the
// source (file or command line).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "core/error.h"

namespace rayfusion {

using ConfigValue = std::variant<bool, int64_t, double, std::string, std::vector<int64_t>,
                                 std::vector<double>, std::vector<std::string>>;

enum class ConfigType { kBool, kInt, kDouble, kString, kIntList, kDoubleList, kStringList };

const char* ConfigTypeName(ConfigType type);

struct ConfigEntry {
  std::string key;
  ConfigType type = ConfigType::kString;
  ConfigValue value;
  std::string doc;                      // what it is, with its unit
  std::optional<double> min_value;      // inclusive; for numbers and each element of number lists
  std::optional<double> max_value;      // inclusive
  std::vector<std::string> choices;     // allowed strings (empty: any)
  std::string source = "default";       // where the current value came from
};

class Config {
 public:
  // `tree` (the declared defaults), then `config_file` (if not empty), then `overrides` ("a.b=value").
  // config/config_tree.h's LoadConfig does this with the project's whole tree.
  static Config Load(Config tree, const std::string& config_file, const std::vector<std::string>& overrides = {});

  // Declares a leaf (used by the option binder's declare mode). Throws if the key exists.
  ConfigEntry& Declare(const std::string& key, ConfigValue default_value, const std::string& doc);
  ConfigEntry& Declare(const std::string& key, ConfigValue default_value, const std::string& doc,
                       double min_value, double max_value);
  ConfigEntry& DeclareChoice(const std::string& key, const std::string& default_value,
                             const std::string& doc, std::vector<std::string> choices);

  // Merges a YAML file (resolving `_base_`, relative to the file) over the current values.
  void MergeFile(const std::string& path);
  // Merges a parsed YAML mapping; `source` names it in errors.
  void MergeYamlText(const std::string& yaml_text, const std::string& source);
  // Applies "key.sub=value" (value parsed as YAML: numbers, true/false, [a, b] lists).
  void MergeOverride(const std::string& assignment);
  void MergeOverrides(const std::vector<std::string>& assignments);

  bool Has(const std::string& key) const;
  const ConfigEntry& Entry(const std::string& key) const;
  const std::map<std::string, ConfigEntry>& Entries() const { return entries_; }

  bool GetBool(const std::string& key) const;
  int64_t GetInt(const std::string& key) const;
  double GetDouble(const std::string& key) const;
  const std::string& GetString(const std::string& key) const;
  std::vector<int64_t> GetIntList(const std::string& key) const;
  std::vector<double> GetDoubleList(const std::string& key) const;
  std::vector<std::string> GetStringList(const std::string& key) const;

  // Typed setters with the same validation as merging (source "code").
  void Set(const std::string& key, const ConfigValue& value, const std::string& source = "code");

  // Nested YAML of the resolved values; with `with_docs`, each leaf carries its doc as a comment.
  std::string ToYaml(bool with_docs = false) const;
  // Nested JSON text of the resolved values.
  std::string ToJson(int indent = 2) const;
  // One leaf's value as YAML text (e.g. "32", "[1, 2]", "\"scannet\"").
  std::string ToYamlValue(const std::string& key) const;
  // Writes ToYaml(true) atomically to `path`.
  void Save(const std::string& path) const;

  // The config file(s) merged so far, in order (for logs).
  const std::vector<std::string>& Files() const { return files_; }

 private:
  void SetFromYaml(const std::string& key, const void* yaml_node, const std::string& source);
  void MergeNode(const void* yaml_node, const std::string& prefix, const std::string& source);
  void MergeFileRecursive(const std::string& path, std::vector<std::string>& chain);
  ConfigEntry& MutableEntry(const std::string& key, const std::string& source);

  std::map<std::string, ConfigEntry> entries_;
  std::vector<std::string> files_;
};

// Error type for every configuration problem (message names key and source); a rayfusion::Error, so that
// `catch (const Error&)` sees configuration problems too.
class ConfigError : public Error {
 public:
  using Error::Error;
};

}  // namespace rayfusion
