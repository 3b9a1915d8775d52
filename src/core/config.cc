#include "core/config.h"

#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/config_source.h"
#include "core/file_util.h"
#include "core/renamed_config_keys.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

ConfigType TypeOf(const ConfigValue& v) {
  return static_cast<ConfigType>(v.index());
}

std::string Where(const std::string& key, const std::string& source) {
  return "config key '" + key + "' (from " + source + ")";
}

template <typename T>
T ScalarAs(const YAML::Node& node, const std::string& key, const std::string& source,
           const char* type_name) {
  if (!node.IsScalar()) {
    throw ConfigError(Where(key, source) + ": expected " + type_name + ", got a " +
                      (node.IsSequence() ? "list" : "mapping"));
  }
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw ConfigError(Where(key, source) + ": expected " + type_name + ", got '" + node.Scalar() + "'");
  }
}

bool ParseBool(const YAML::Node& node, const std::string& key, const std::string& source) {
  return ScalarAs<bool>(node, key, source, "true/false");
}

int64_t ParseInt(const YAML::Node& node, const std::string& key, const std::string& source) {
  const std::string text = node.IsScalar() ? node.Scalar() : "";
  // yaml-cpp happily truncates "1.5" to an int on some paths; reject anything not an integer literal.
  if (node.IsScalar() && text.find_first_of(".eE") != std::string::npos &&
      text.find("0x") == std::string::npos) {
    throw ConfigError(Where(key, source) + ": expected an integer, got '" + text + "'");
  }
  return ScalarAs<int64_t>(node, key, source, "an integer");
}

double ParseDouble(const YAML::Node& node, const std::string& key, const std::string& source) {
  const double v = ScalarAs<double>(node, key, source, "a number");
  if (!std::isfinite(v)) throw ConfigError(Where(key, source) + ": value must be finite");
  return v;
}

template <typename T, typename F>
std::vector<T> ParseList(const YAML::Node& node, const std::string& key, const std::string& source,
                         F parse) {
  if (!node.IsSequence()) {
    if (node.IsScalar() && node.Scalar().empty()) return {};
    throw ConfigError(Where(key, source) + ": expected a list like [a, b], got '" +
                      (node.IsScalar() ? node.Scalar() : std::string("a mapping")) + "'");
  }
  std::vector<T> out;
  for (const auto& item : node) out.push_back(parse(item, key, source));
  return out;
}

std::string ParseString(const YAML::Node& node, const std::string& key, const std::string& source) {
  if (node.IsNull()) return "";
  return ScalarAs<std::string>(node, key, source, "a string");
}

void CheckRange(const ConfigEntry& e, double v, const std::string& source) {
  if ((e.min_value && v < *e.min_value) || (e.max_value && v > *e.max_value)) {
    std::ostringstream msg;
    msg << Where(e.key, source) << ": value " << v << " out of range [";
    msg << (e.min_value ? std::to_string(*e.min_value) : "-inf") << ", "
        << (e.max_value ? std::to_string(*e.max_value) : "inf") << "]";
    throw ConfigError(msg.str());
  }
}

void Validate(const ConfigEntry& e, const ConfigValue& v, const std::string& source) {
  if (TypeOf(v) != e.type) {
    throw ConfigError(Where(e.key, source) + ": expected " + ConfigTypeName(e.type) + ", got " +
                      ConfigTypeName(TypeOf(v)));
  }
  if (const auto* i = std::get_if<int64_t>(&v)) CheckRange(e, static_cast<double>(*i), source);
  if (const auto* d = std::get_if<double>(&v)) CheckRange(e, *d, source);
  if (const auto* il = std::get_if<std::vector<int64_t>>(&v))
    for (auto x : *il) CheckRange(e, static_cast<double>(x), source);
  if (const auto* dl = std::get_if<std::vector<double>>(&v))
    for (auto x : *dl) CheckRange(e, x, source);
  if (const auto* s = std::get_if<std::string>(&v)) {
    if (!e.choices.empty() &&
        std::find(e.choices.begin(), e.choices.end(), *s) == e.choices.end()) {
      std::string list;
      for (const auto& c : e.choices) list += (list.empty() ? "" : ", ") + c;
      throw ConfigError(Where(e.key, source) + ": '" + *s + "' is not one of {" + list + "}");
    }
  }
}

void EmitValue(YAML::Emitter& out, const ConfigValue& v) {
  std::visit(
      [&](const auto& x) {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, std::vector<int64_t>> ||
                      std::is_same_v<T, std::vector<double>> ||
                      std::is_same_v<T, std::vector<std::string>>) {
          out << YAML::Flow << YAML::BeginSeq;
          for (const auto& item : x) out << item;
          out << YAML::EndSeq;
        } else if constexpr (std::is_same_v<T, double>) {
          // Keep a decimal point so the file re-reads as a number of the same type.
          std::ostringstream s;
          s.precision(10);
          s << x;
          std::string text = s.str();
          if (text.find_first_of(".eE") == std::string::npos) text += ".0";
          out << text;
        } else if constexpr (std::is_same_v<T, std::string>) {
          out << YAML::DoubleQuoted << x;
        } else {
          out << x;
        }
      },
      v);
}

nlohmann::json ToJsonValue(const ConfigValue& v) {
  return std::visit([](const auto& x) { return nlohmann::json(x); }, v);
}

// Splits "a.b.c" into parts.
std::vector<std::string> SplitKey(const std::string& key) {
  std::vector<std::string> parts;
  std::stringstream in(key);
  std::string part;
  while (std::getline(in, part, '.')) parts.push_back(part);
  return parts;
}

}  // namespace

const char* ConfigTypeName(ConfigType type) {
  switch (type) {
    case ConfigType::kBool: return "a boolean";
    case ConfigType::kInt: return "an integer";
    case ConfigType::kDouble: return "a number";
    case ConfigType::kString: return "a string";
    case ConfigType::kIntList: return "a list of integers";
    case ConfigType::kDoubleList: return "a list of numbers";
    case ConfigType::kStringList: return "a list of strings";
  }
  return "?";
}

ConfigEntry& Config::Declare(const std::string& key, ConfigValue default_value, const std::string& doc) {
  if (entries_.count(key)) throw ConfigError("config key '" + key + "' declared twice");
  for (const auto& [other, _] : entries_) {
    if (other.rfind(key + ".", 0) == 0 || key.rfind(other + ".", 0) == 0)
      throw ConfigError("config key '" + key + "' clashes with '" + other + "'");
  }
  ConfigEntry e;
  e.key = key;
  e.type = TypeOf(default_value);
  e.value = std::move(default_value);
  e.doc = doc;
  return entries_[key] = std::move(e);
}

ConfigEntry& Config::Declare(const std::string& key, ConfigValue default_value, const std::string& doc,
                             double min_value, double max_value) {
  ConfigEntry& e = Declare(key, std::move(default_value), doc);
  e.min_value = min_value;
  e.max_value = max_value;
  Validate(e, e.value, "default");
  return e;
}

ConfigEntry& Config::DeclareChoice(const std::string& key, const std::string& default_value,
                                   const std::string& doc, std::vector<std::string> choices) {
  ConfigEntry& e = Declare(key, default_value, doc);
  e.choices = std::move(choices);
  Validate(e, e.value, "default");
  return e;
}

Config Config::Load(Config tree, const std::string& config_file, const std::vector<std::string>& overrides) {
  Config cfg = std::move(tree);
  if (!config_file.empty()) cfg.MergeFile(config_file);
  cfg.MergeOverrides(overrides);
  return cfg;
}

ConfigEntry& Config::MutableEntry(const std::string& key, const std::string& source) {
  auto it = entries_.find(key);
  if (it == entries_.end()) {
    const auto renamed = RenamedConfigKeys().find(key);
    if (renamed != RenamedConfigKeys().end() && entries_.count(renamed->second)) {
      spdlog::warn("config key '{}' (from {}) is now '{}'", key, source, renamed->second);
      return entries_.at(renamed->second);
    }
    // Suggest keys sharing the last component or the section, the usual typo cases.
    std::string hint;
    const auto parts = SplitKey(key);
    for (const auto& [k, _] : entries_) {
      const auto kp = SplitKey(k);
      if ((!parts.empty() && kp.back() == parts.back()) ||
          (parts.size() > 1 && kp.size() == parts.size() && kp[0] == parts[0] &&
           kp.back().substr(0, 3) == parts.back().substr(0, 3))) {
        hint += (hint.empty() ? "" : ", ") + k;
      }
    }
    throw ConfigError("unknown config key '" + key + "' (from " + source + ")" +
                      (hint.empty() ? "" : "; did you mean: " + hint + "?") +
                      " Run `rayfusion info --all-keys` for the list.");
  }
  return it->second;
}

void Config::SetFromYaml(const std::string& key, const void* node_ptr, const std::string& source) {
  const YAML::Node& node = *static_cast<const YAML::Node*>(node_ptr);
  ConfigEntry& e = MutableEntry(key, source);
  ConfigValue v;
  switch (e.type) {
    case ConfigType::kBool: v = ParseBool(node, key, source); break;
    case ConfigType::kInt: v = ParseInt(node, key, source); break;
    case ConfigType::kDouble: v = ParseDouble(node, key, source); break;
    case ConfigType::kString: v = ParseString(node, key, source); break;
    case ConfigType::kIntList: v = ParseList<int64_t>(node, key, source, ParseInt); break;
    case ConfigType::kDoubleList: v = ParseList<double>(node, key, source, ParseDouble); break;
    case ConfigType::kStringList: v = ParseList<std::string>(node, key, source, ParseString); break;
  }
  Validate(e, v, source);
  e.value = std::move(v);
  e.source = source;
}

void Config::MergeNode(const void* node_ptr, const std::string& prefix, const std::string& source) {
  const YAML::Node& node = *static_cast<const YAML::Node*>(node_ptr);
  for (const auto& item : node) {
    if (!item.first.IsScalar())
      throw ConfigError(source + ": a key under '" + (prefix.empty() ? std::string("the top level") : prefix) +
                        "' is a list or a mapping; keys are names");
    const std::string name = item.first.Scalar();
    if (prefix.empty() && name == "_base_") continue;
    const std::string key = prefix.empty() ? name : prefix + "." + name;
    const YAML::Node& child = item.second;
    if (child.IsMap() && !entries_.count(key)) {
      MergeNode(&child, key, source);
    } else {
      SetFromYaml(key, &child, source);
    }
  }
}

void Config::MergeYamlText(const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& ex) {
    throw ConfigError(source + ": invalid YAML: " + ex.what());
  }
  if (root.IsNull()) return;
  if (!root.IsMap()) throw ConfigError(source + ": top level must be a mapping of keys");
  MergeNode(&root, "", source);
}

void Config::MergeFileRecursive(const std::string& path, std::vector<std::string>& chain) {
  const std::string canonical = fs::weakly_canonical(path).string();
  if (std::find(chain.begin(), chain.end(), canonical) != chain.end())
    throw ConfigError(path + ": `_base_` inheritance forms a cycle");
  chain.push_back(canonical);
  if (!fs::is_regular_file(path))
    throw ConfigError("config file '" + path + "' " + (fs::exists(path) ? "is not a file" : "does not exist"));
  const std::string text = ReadTextFile(path);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& ex) {
    throw ConfigError(path + ": invalid YAML: " + ex.what());
  }
  if (!root.IsNull() && !root.IsMap()) throw ConfigError(path + ": top level must be a mapping of keys");
  if (root.IsMap() && root["_base_"]) {
    const YAML::Node base = root["_base_"];
    // A file name, or a list of them; each must name a config file (relative to this one).
    auto name_of = [&](const YAML::Node& b) {
      if (!b.IsScalar() || b.Scalar().empty())
        throw ConfigError(path + ": `_base_` must be a config file name or a list of them");
      return b.Scalar();
    };
    std::vector<std::string> bases;
    if (base.IsSequence()) {
      for (const auto& b : base) bases.push_back(name_of(b));
    } else {
      bases.push_back(name_of(base));
    }
    for (const auto& b : bases) {
      const fs::path base_path = fs::path(b).is_absolute() ? fs::path(b) : fs::path(path).parent_path() / b;
      if (!fs::is_regular_file(base_path))
        throw ConfigError(path + ": `_base_` names '" + b + "' (" + base_path.string() + "), which " +
                          (fs::exists(base_path) ? "is not a file" : "does not exist"));
      try {
        MergeFileRecursive(base_path.string(), chain);
      } catch (const ConfigError& e) {
        // A problem in a base file: say which file asked for it, so that the chain is visible.
        throw ConfigError(std::string(e.what()) + " (in the `_base_` of " + path + ")");
      }
    }
  }
  if (root.IsMap()) MergeNode(&root, "", path);
  files_.push_back(path);
  chain.pop_back();
}

void Config::MergeFile(const std::string& path) {
  std::vector<std::string> chain;
  MergeFileRecursive(path, chain);
}

void Config::MergeOverride(const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw ConfigError("command-line override '" + assignment + "' is not of the form key.sub=value");
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  YAML::Node node;
  try {
    node = YAML::Load(text);
  } catch (const YAML::Exception& ex) {
    throw ConfigError(Where(key, kCommandLineSource) + ": cannot parse '" + text + "': " + ex.what());
  }
  // An empty right-hand side means the empty string (or empty list).
  if (text.empty()) node = YAML::Node(std::string());
  SetFromYaml(key, &node, kCommandLineSource);
}

void Config::MergeOverrides(const std::vector<std::string>& assignments) {
  for (const auto& a : assignments) MergeOverride(a);
}

bool Config::Has(const std::string& key) const { return entries_.count(key) > 0; }

const ConfigEntry& Config::Entry(const std::string& key) const {
  auto it = entries_.find(key);
  if (it == entries_.end()) throw ConfigError("config key '" + key + "' is not declared (bug)");
  return it->second;
}

namespace {
template <typename T>
const T& GetAs(const Config& cfg, const std::string& key) {
  const ConfigEntry& e = cfg.Entry(key);
  const T* v = std::get_if<T>(&e.value);
  if (!v) throw ConfigError("config key '" + key + "' is " + ConfigTypeName(e.type) + " (bug: read as another type)");
  return *v;
}
}  // namespace

bool Config::GetBool(const std::string& key) const { return GetAs<bool>(*this, key); }
int64_t Config::GetInt(const std::string& key) const { return GetAs<int64_t>(*this, key); }
double Config::GetDouble(const std::string& key) const { return GetAs<double>(*this, key); }
const std::string& Config::GetString(const std::string& key) const { return GetAs<std::string>(*this, key); }
std::vector<int64_t> Config::GetIntList(const std::string& key) const {
  return GetAs<std::vector<int64_t>>(*this, key);
}
std::vector<double> Config::GetDoubleList(const std::string& key) const {
  return GetAs<std::vector<double>>(*this, key);
}
std::vector<std::string> Config::GetStringList(const std::string& key) const {
  return GetAs<std::vector<std::string>>(*this, key);
}

void Config::Set(const std::string& key, const ConfigValue& value, const std::string& source) {
  ConfigEntry& e = MutableEntry(key, source);
  // Accept an int where a double is declared: a natural thing to write in code.
  ConfigValue v = value;
  if (e.type == ConfigType::kDouble && std::holds_alternative<int64_t>(v))
    v = static_cast<double>(std::get<int64_t>(v));
  Validate(e, v, source);
  e.value = std::move(v);
  e.source = source;
}

std::string Config::ToYaml(bool with_docs) const {
  YAML::Emitter out;
  out << YAML::BeginMap;
  std::vector<std::string> open;  // currently open section path
  for (const auto& [key, e] : entries_) {
    auto parts = SplitKey(key);
    const std::vector<std::string> section(parts.begin(), parts.end() - 1);
    size_t common = 0;
    while (common < open.size() && common < section.size() && open[common] == section[common]) ++common;
    while (open.size() > common) {
      out << YAML::EndMap;
      open.pop_back();
    }
    while (open.size() < section.size()) {
      out << YAML::Key << section[open.size()] << YAML::Value << YAML::BeginMap;
      open.push_back(section[open.size()]);
    }
    out << YAML::Key << parts.back() << YAML::Value;
    EmitValue(out, e.value);
    if (with_docs && !e.doc.empty()) out << YAML::Comment(e.doc);
  }
  while (!open.empty()) {
    out << YAML::EndMap;
    open.pop_back();
  }
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::string Config::ToJson(int indent) const {
  nlohmann::json root = nlohmann::json::object();
  for (const auto& [key, e] : entries_) {
    nlohmann::json* node = &root;
    const auto parts = SplitKey(key);
    for (size_t i = 0; i + 1 < parts.size(); ++i) node = &(*node)[parts[i]];
    (*node)[parts.back()] = ToJsonValue(e.value);
  }
  return root.dump(indent);
}

std::string Config::ToYamlValue(const std::string& key) const {
  YAML::Emitter out;
  EmitValue(out, Entry(key).value);
  return out.c_str();
}

void Config::Save(const std::string& path) const { AtomicWriteFile(path, ToYaml(true)); }

}  // namespace rayfusion
