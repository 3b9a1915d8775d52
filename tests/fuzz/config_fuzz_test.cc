// The config parser under fuzzing: a run config inheriting a base (`_base_`) and the full documented config
// (`config.yaml` of a run) mutated at random (truncation, random bytes, YAML punctuation, lines removed,
// duplicated or re-indented) and on purpose (values of the wrong type, non-finite or out of range, `_base_`
// cycles and bad targets, alias bombs, deep nesting). A case ends with the config loaded (a mutation may
// leave valid YAML) or a rayfusion::Error naming the file; a sample also by `rayfusion info --all-keys`.
#include <gtest/gtest.h>

#include <fstream>

#include "core/config.h"
#include "core/error.h"
#include "fuzz_harness.h"
#include "support/testing.h"
#include "config/config_tree.h"

namespace rayfusion::fuzz {
namespace {

const char kBase[] =
    "# the base every run shares\n"
    "train:\n"
    "  batch_size: 2\n"
    "  weight_decay: 0.0001\n"
    "eval:\n"
    "  depth_max_m: 9.5\n";

const char kRun[] =
    "# a run: inherits base.yaml\n"
    "_base_: base.yaml\n"
    "data:\n"
    "  name: folder\n"
    "  root: /data/recording\n"
    "  train_frames: [0, 140]\n"
    "  kitti:\n"
    "    cameras: [image_02]\n"
    "  clip:\n"
    "    length: 3\n"
    "  sparse:\n"
    "    num_points: 300\n"
    "model:\n"
    "  name: rayfusion\n"
    "  num_planes: 16\n"
    "  depth_max_m: 10.0\n"
    "train:\n"
    "  lr: 0.001\n"
    "  detach_state: false\n"
    "system:\n"
    "  seed: 7\n";

void WriteBytes(const fs::path& path, const std::string& bytes) {
  fs::remove_all(path);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  size_t start = 0;
  while (start < text.size()) {
    const size_t end = text.find('\n', start);
    lines.push_back(text.substr(start, end == std::string::npos ? std::string::npos : end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return lines;
}

std::string Join(const std::vector<std::string>& lines) {
  std::string out;
  for (const auto& l : lines) out += l + "\n";
  return out;
}

// Replaces the value of `key:` (the first line whose trimmed text starts with it) by `value`.
std::string WithValue(const std::string& text, const std::string& key, const std::string& value) {
  std::vector<std::string> lines = Lines(text);
  for (std::string& l : lines) {
    const size_t at = l.find_first_not_of(' ');
    if (at != std::string::npos && l.compare(at, key.size() + 1, key + ":") == 0) {
      l = l.substr(0, at + key.size() + 1) + " " + value;
      break;
    }
  }
  return Join(lines);
}

struct ConfigCases {
  std::vector<Case> cases;
  std::vector<bool> child_only;  // may crash an in-process parser (deep nesting): run as a child only
};

void AddTextCases(const std::string& file, const std::string& text, Rng& rng, int random_cases, ConfigCases& out) {
  auto add = [&](const std::string& what, const std::string& changed, bool may_stay_valid, bool child_only = false) {
    Case c;
    c.name = file + ": " + what;
    c.rel = file;
    c.apply = [file, changed](const fs::path& root) { WriteBytes(root / file, changed); };
    c.may_stay_valid = may_stay_valid;
    out.cases.push_back(std::move(c));
    out.child_only.push_back(child_only);
  };
  const std::vector<std::string> punctuation = {":", "- ", "[", "]", "{", "}", "&anchor ", "*alias", "!!binary ", "%", "|",
                                                ">", "\t", "\"", "'", "? ", "#", ",", std::string(1, '\0'), "\xff\xfe", "\r"};
  for (int k = 0; k < random_cases; ++k) {
    const size_t n = rng.Below(text.size());
    add(StrCat("truncated to ", n, " bytes"), text.substr(0, n), true);
    std::string changed = text;
    for (int b = 0; b < 3; ++b) changed[rng.Below(changed.size())] = static_cast<char>(rng.Below(256));
    add(StrCat("random bytes (", k + 1, ")"), changed, true);
    const std::string& p = punctuation[rng.Below(punctuation.size())];
    const size_t at = rng.Below(text.size());
    const std::string shown = p == "\t" ? "\\t" : p == "\r" ? "\\r" : p[0] == '\0' ? "\\0" : p;
    add(StrCat("'", shown, "' inserted at ", at), text.substr(0, at) + p + text.substr(at), true);
    std::vector<std::string> lines = Lines(text);
    const size_t line = rng.Below(lines.size());
    switch (k % 4) {
      case 0: lines.erase(lines.begin() + static_cast<std::ptrdiff_t>(line)); break;
      case 1: lines.insert(lines.begin() + static_cast<std::ptrdiff_t>(line), lines[line]); break;
      case 2: lines[line] = " " + lines[line]; break;
      default: lines[line] = lines[line].substr(std::min<size_t>(lines[line].find_first_not_of(' '), lines[line].size())); break;
    }
    const char* op[] = {"removed", "duplicated", "indented by one space", "dedented"};
    add(StrCat("line ", line + 1, " ", op[k % 4]), Join(lines), true);
  }
}

ConfigCases MakeConfigCases(const std::string& full_yaml) {
  ConfigCases out;
  Rng rng(0xc0f1);
  AddTextCases("run.yaml", kRun, rng, 10, out);
  AddTextCases("base.yaml", kBase, rng, 3, out);
  AddTextCases("full.yaml", full_yaml, rng, 6, out);
  auto add = [&](const std::string& file, const std::string& what, const std::string& changed, bool child_only = false) {
    Case c;
    c.name = file + ": " + what;
    c.rel = file;
    c.apply = [file, changed](const fs::path& root) { WriteBytes(root / file, changed); };
    out.cases.push_back(std::move(c));
    out.child_only.push_back(child_only);
  };
  // Values the keys cannot take.
  const std::vector<std::pair<std::string, std::vector<std::string>>> bad_values = {
      {"num_planes", {".nan", "1e999", "16.5", "-3", "99999999999999999999", "[16]", "{a: 1}", "sixteen", "~", "0x7fffffffffffffffff"}},
      {"depth_max_m", {".nan", ".inf", "-.inf", "1e999", "[1, 2]", "ten", "''", "-1"}},
      {"detach_state", {"maybe", "2", "[true]", "{}", "~"}},
      {"train_frames", {"[0, -1]", "[a, b]", "5", "[[0, 1], 2]", "[0, 1e999]", "{a: 1}"}},
      {"cameras", {"image_02", "[[image_02]]", "{}"}},
      {"name", {"[rayfusion]", "{a: b}"}},
      {"seed", {"-1", "1e30", "4294967296", "seven"}}};
  for (const auto& [key, values] : bad_values)
    for (const std::string& v : values) add("run.yaml", StrCat(key, ": ", v), WithValue(kRun, key, v));
  add("run.yaml", "an unknown key", std::string(kRun) + "model:\n  num_plane: 16\n");
  add("run.yaml", "an unknown section", std::string(kRun) + "modle:\n  name: rayfusion\n");
  add("run.yaml", "a list at the top level", "- a\n- b\n");
  add("run.yaml", "a scalar at the top level", "just text\n");
  // `_base_` pointing nowhere useful.
  for (const auto& [what, value] : std::vector<std::pair<std::string, std::string>>{
           {"_base_ is itself", "run.yaml"},
           {"_base_ is missing", "missing.yaml"},
           {"_base_ is a folder", "."},
           {"_base_ is a binary file", "binary.yaml"},
           {"_base_ lists a missing file", "[base.yaml, missing.yaml]"},
           {"_base_ is a mapping", "{file: base.yaml}"},
           {"_base_ is a list of lists", "[[base.yaml]]"},
           {"_base_ is empty", "''"},
           {"_base_ is null", "~"},
           {"_base_ is a number", "12"}})
    add("run.yaml", what, WithValue(kRun, "_base_", value));
  add("base.yaml", "_base_ cycle through the base", std::string(kBase) + "_base_: run.yaml\n");
  // An alias bomb: 9 levels of 10 references (10^9 strings if expanded).
  std::string bomb = std::string(kRun) + "bomb:\n  l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int level = 1; level < 9; ++level) {
    bomb += StrCat("  l", level, ": &l", level, " [");
    for (int k = 0; k < 10; ++k) bomb += StrCat(k ? ", " : "", "*l", level - 1);
    bomb += "]\n";
  }
  add("run.yaml", "an alias bomb", bomb);
  add("run.yaml", "100000 nested lists", WithValue(kRun, "cameras", std::string(100000, '[') + std::string(100000, ']')), true);
  add("run.yaml", "100000 nested mappings", WithValue(kRun, "cameras", [] {
        std::string s;
        for (int i = 0; i < 100000; ++i) s += "{a: ";
        return s + "1" + std::string(100000, '}');
      }()), true);
  add("run.yaml", "a 5 MB comment line", std::string(kRun) + "# " + std::string(5 << 20, 'x') + "\n");
  out.cases.back().may_stay_valid = true;  // a comment: valid, only large
  return out;
}

TEST(ConfigFuzz, EveryMutationLoadsOrIsAnErrorNamingTheFile) {
  testing::TempDir dir;
  const fs::path pristine = dir / "pristine";
  fs::create_directories(pristine);
  WriteBytes(pristine / "base.yaml", kBase);
  WriteBytes(pristine / "run.yaml", kRun);
  const std::string full = DefaultConfig().ToYaml(true);
  WriteBytes(pristine / "full.yaml", full);
  WriteBytes(pristine / "binary.yaml", std::string("\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", 18));
  // The pristine files load.
  ASSERT_NO_THROW(LoadConfig((pristine / "run.yaml").string()));
  ASSERT_NO_THROW(LoadConfig((pristine / "full.yaml").string()));

  const ConfigCases made = MakeConfigCases(full);
  const fs::path root = dir / "case";
  auto load_path = [&](const Case& c) {
    // The file the user names: base.yaml is reached through run.yaml.
    return (root / (c.rel == "base.yaml" ? fs::path("run.yaml") : c.rel)).string();
  };
  Tally tally;
  std::vector<Outcome> outcomes;
  {
    ScopedMemoryBound bound(uint64_t{2} << 30);
    for (size_t i = 0; i < made.cases.size(); ++i) {
      const Case& c = made.cases[i];
      if (made.child_only[i]) {
        outcomes.push_back(Outcome::kFailure);  // decided by the child below
        continue;
      }
      ResetCopy(pristine, root);
      c.apply(root);
      const Result r = RunInProcess(c, root, [&] {
        LoadConfig(load_path(c));
        return std::vector<std::string>{};
      });
      tally.Add(c, r);
      outcomes.push_back(r.outcome);
    }
  }
  // Children: the cases that may crash an in-process parser, and every 12th other one.
  Tally children;
  for (size_t i = 0; i < made.cases.size(); ++i) {
    if (!made.child_only[i] && i % 16 != 5) continue;
    const Case& c = made.cases[i];
    ResetCopy(pristine, root);
    c.apply(root);
    Result r = RunChild(c, root, {"info", "--config", load_path(c), "--all-keys"});
    if (made.child_only[i]) {
      tally.Add(c, r);
    } else if (r.outcome != Outcome::kFailure && r.outcome != outcomes[i]) {
      r = {Outcome::kFailure, StrCat("in-process ", OutcomeName(outcomes[i]), ", `rayfusion info` ", OutcomeName(r.outcome))};
    }
    children.Add(c, r);
  }
  ReportTallies(tally, "config parser", children, "config `rayfusion info` (child processes)", "`rayfusion info`: ");
  EXPECT_GE(tally.cases(), 100);
}

}  // namespace
}  // namespace rayfusion::fuzz
