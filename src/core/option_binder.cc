#include "core/option_binder.h"

#include <algorithm>
#include <sstream>

namespace rayfusion {

namespace {

ConfigType TypeOf(const ConfigValue& v) { return static_cast<ConfigType>(v.index()); }

// A value as the config file would spell it.
std::string YamlText(const ConfigValue& value) {
  Config scratch;
  scratch.Declare("value", value, "");
  return scratch.ToYamlValue("value");
}

std::string Where(const ConfigEntry& e) { return "config key '" + e.key + "' (from " + e.source + ")"; }

void CheckRange(const ConfigEntry& e, double v, double lo, double hi) {
  if (v >= lo && v <= hi) return;
  std::ostringstream msg;
  msg << Where(e) << ": value " << v << " out of range [" << std::to_string(lo) << ", " << std::to_string(hi) << "]";
  throw ConfigError(msg.str());
}

}  // namespace

OptionBinder::OptionBinder(Config* tree) : tree_(tree) {}
OptionBinder::OptionBinder(const Config& cfg) : cfg_(&cfg) {}

const ConfigValue& OptionBinder::Bind(const std::string& key, ConfigValue value, const Spec& spec) {
  const ConfigType type = TypeOf(value);
  if (tree_ != nullptr) {
    if (!tree_->Has(key)) {
      if (spec.doc.empty())
        throw ConfigError("config key '" + key + "' is bound without a doc before the binding that documents it "
                          "(declare the struct that owns it first)");
      if (!spec.choices.empty())
        return tree_->DeclareChoice(key, std::get<std::string>(value), spec.doc, spec.choices).value;
      if (spec.lo) return tree_->Declare(key, std::move(value), spec.doc, *spec.lo, *spec.hi).value;
      return tree_->Declare(key, std::move(value), spec.doc).value;
    }
    const ConfigEntry& e = tree_->Entry(key);
    if (!spec.doc.empty())
      throw ConfigError("config key '" + key + "' is documented by two bindings: bind it with key and field only "
                        "everywhere but in the struct that owns it");
    if (e.type != type)
      throw ConfigError("config key '" + key + "' is bound as " + ConfigTypeName(e.type) + " and as " +
                        ConfigTypeName(type));
    if (e.value != value)
      throw ConfigError("config key '" + key + "' is bound with two defaults, " + tree_->ToYamlValue(key) + " and " +
                        YamlText(value) + ": a key has one default");
    return e.value;
  }
  const ConfigEntry& e = cfg_->Entry(key);
  if (e.type != type)
    throw ConfigError(Where(e) + ": the config holds " + ConfigTypeName(e.type) + ", the option is " +
                      ConfigTypeName(type));
  if (spec.lo) {
    if (const auto* i = std::get_if<int64_t>(&e.value)) CheckRange(e, static_cast<double>(*i), *spec.lo, *spec.hi);
    if (const auto* d = std::get_if<double>(&e.value)) CheckRange(e, *d, *spec.lo, *spec.hi);
    if (const auto* il = std::get_if<std::vector<int64_t>>(&e.value))
      for (auto x : *il) CheckRange(e, static_cast<double>(x), *spec.lo, *spec.hi);
    if (const auto* dl = std::get_if<std::vector<double>>(&e.value))
      for (auto x : *dl) CheckRange(e, x, *spec.lo, *spec.hi);
  }
  if (!spec.choices.empty()) {
    const std::string& s = std::get<std::string>(e.value);
    if (std::find(spec.choices.begin(), spec.choices.end(), s) == spec.choices.end()) {
      std::string list;
      for (const auto& c : spec.choices) list += (list.empty() ? "" : ", ") + c;
      throw ConfigError(Where(e) + ": '" + s + "' is not one of {" + list + "}");
    }
  }
  return e.value;
}

int64_t OptionBinder::BindInt(const std::string& key, int64_t value, const Spec& spec) {
  return std::get<int64_t>(Bind(key, value, spec));
}

std::string OptionBinder::BindChoice(const std::string& key, const std::string& value, const Spec& spec) {
  return std::get<std::string>(Bind(key, value, spec));
}

void OptionBinder::ThrowUnnamedEnum(const std::string& key) {
  throw ConfigError("config key '" + key + "': the field's value has no name among the binding's choices (bug)");
}

void OptionBinder::Bool(const std::string& key, bool* field, const std::string& doc) {
  *field = std::get<bool>(Bind(key, *field, Spec{doc, std::nullopt, std::nullopt, {}}));
}

void OptionBinder::Real(const std::string& key, double* field, const std::string& doc, double lo, double hi) {
  *field = std::get<double>(Bind(key, *field, Spec{doc, lo, hi, {}}));
}

void OptionBinder::Str(const std::string& key, std::string* field, const std::string& doc) {
  *field = std::get<std::string>(Bind(key, *field, Spec{doc, std::nullopt, std::nullopt, {}}));
}

void OptionBinder::Choice(const std::string& key, std::string* field, const std::string& doc,
                          std::vector<std::string> choices) {
  *field = BindChoice(key, *field, Spec{doc, std::nullopt, std::nullopt, std::move(choices)});
}

void OptionBinder::Ints(const std::string& key, std::vector<int64_t>* field, const std::string& doc, double lo,
                        double hi) {
  *field = std::get<std::vector<int64_t>>(Bind(key, *field, Spec{doc, lo, hi, {}}));
}

void OptionBinder::Reals(const std::string& key, std::vector<double>* field, const std::string& doc, double lo,
                         double hi) {
  *field = std::get<std::vector<double>>(Bind(key, *field, Spec{doc, lo, hi, {}}));
}

void OptionBinder::Strs(const std::string& key, std::vector<std::string>* field, const std::string& doc) {
  *field = std::get<std::vector<std::string>>(Bind(key, *field, Spec{doc, std::nullopt, std::nullopt, {}}));
}

void OptionBinder::Bool(const std::string& key, bool* field) { *field = std::get<bool>(Bind(key, *field, Spec{})); }

void OptionBinder::Real(const std::string& key, double* field) {
  *field = std::get<double>(Bind(key, *field, Spec{}));
}

void OptionBinder::Str(const std::string& key, std::string* field) {
  *field = std::get<std::string>(Bind(key, *field, Spec{}));
}

}  // namespace rayfusion
