#include "fuzz_harness.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>

#include <cctype>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <algorithm>
#include <fstream>
#include <iostream>
#include <mutex>
#include <sstream>
#include <typeinfo>

#include "core/crc32.h"
#include "core/error.h"
#include "core/subprocess.h"
#include "support/testing.h"

namespace rayfusion::fuzz {

uint64_t Rng::Next() {
  uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

uint64_t Rng::Below(uint64_t n) { return Next() % n; }

namespace {

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// ---- images ----

bool IsPng(const std::string& b) { return b.size() > 8 && b.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0; }


void PutBe(std::string& s, size_t at, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) s[at + i] = static_cast<char>((v >> (8 * (bytes - 1 - i))) & 0xFF);
}

// A png whose IHDR claims w x h (CRC recomputed: only the size is wrong), or a jpeg whose frame header does.
std::string WithClaimedSize(std::string b, uint32_t w, uint32_t h) {
  if (IsPng(b)) {
    PutBe(b, 16, w, 4);
    PutBe(b, 20, h, 4);
    PutBe(b, 29, Crc32(b.substr(12, 17)), 4);
    return b;
  }
  for (size_t i = 2; i + 9 < b.size(); ++i) {
    const unsigned char m = static_cast<unsigned char>(b[i + 1]);
    if (static_cast<unsigned char>(b[i]) == 0xFF && (m == 0xC0 || m == 0xC1 || m == 0xC2)) {
      PutBe(b, i + 5, h, 2);
      PutBe(b, i + 7, w, 2);
      return b;
    }
  }
  return b;
}

// Decodes the pristine image, changes it and encodes it again in its own format.
void Reencode(const fs::path& file, const std::function<cv::Mat(const cv::Mat&)>& change) {
  const cv::Mat image = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
  std::vector<uchar> out;
  cv::imencode(file.extension().string(), change(image), out);
  WriteBytes(file, std::string(out.begin(), out.end()));
}

void ReplaceByFolder(const fs::path& file) {
  fs::remove_all(file);
  fs::create_directories(file);
  WriteBytes(file / "inside.txt", "a folder where a file should be\n");
}

// The case of a text target replaced by a folder.
Case FolderCase(const FileTarget& t) {
  const fs::path rel = t.rel;
  Case dir;
  dir.name = t.rel.string() + ": a folder where the file should be";
  dir.rel = rel;
  dir.apply = [rel](const fs::path& root) { ReplaceByFolder(root / rel); };
  return dir;
}

// ---- text ----

struct Token {
  size_t begin, end;
};

// The whitespace-separated tokens of `text` that are whole numbers (strtod reads all of them).
std::vector<Token> NumericTokens(const std::string& text) {
  std::vector<Token> tokens;
  size_t i = 0;
  while (i < text.size()) {
    while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
    const size_t begin = i;
    while (i < text.size() && !std::isspace(static_cast<unsigned char>(text[i]))) ++i;
    if (i == begin) break;
    const std::string token = text.substr(begin, i - begin);
    char* end = nullptr;
    std::strtod(token.c_str(), &end);
    if (end == token.c_str() + token.size()) tokens.push_back({begin, i});
  }
  return tokens;
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::string JoinLines(const std::vector<std::string>& lines) {
  std::string out;
  for (const auto& l : lines) out += l + "\n";
  return out;
}

// A byte that is never part of a number or a path separator: a letter no number spelling uses, punctuation,
// a control character or a high byte.
char NonNumberByte(Rng& rng) {
  static const std::string kBytes = std::string("gGhHjJkKlLmMoOpPqQrRsStTuUvVwWxXyYzZ!\"#$%&'()*,:;<=>?@[]^`{|}~") +
                                    std::string("\x01\x02\x07\x7f\x80\xa0\xfe\xff", 8);
  return kBytes[rng.Below(kBytes.size())];
}

void AddImageCases(const FileTarget& t, const fs::path& pristine, Rng& rng, std::vector<Case>& cases) {
  const std::string bytes = ReadBytes(pristine / t.rel);
  const bool png = IsPng(bytes);
  const std::string name = t.rel.string();
  auto add = [&](const std::string& what, std::function<void(const fs::path&)> apply, bool may_stay_valid = false,
                 std::string must_mention = "") {
    Case c;
    c.name = name + ": " + what;
    c.rel = t.rel;
    c.apply = std::move(apply);
    c.may_stay_valid = may_stay_valid;
    c.must_mention = std::move(must_mention);
    cases.push_back(std::move(c));
  };
  const fs::path rel = t.rel;
  add("empty file", [rel](const fs::path& root) { WriteBytes(root / rel, ""); });
  for (double keep : {0.02, 0.5, 0.97}) {
    const size_t n = std::max<size_t>(1, static_cast<size_t>(bytes.size() * keep));
    add(StrCat("truncated to ", n, " of ", bytes.size(), " bytes"),
        [rel, bytes, n](const fs::path& root) { WriteBytes(root / rel, bytes.substr(0, n)); });
  }
  add("last byte cut", [rel, bytes](const fs::path& root) { WriteBytes(root / rel, bytes.substr(0, bytes.size() - 1)); });
  {
    // Random bytes in the body (past a png's IHDR; past a jpeg's first segments).
    std::string changed = bytes;
    const size_t from = png ? 33 : std::min<size_t>(bytes.size() / 2, 160);
    const size_t to = png ? bytes.size() - 12 : bytes.size() - 2;
    for (int k = 0; k < 6 && to > from; ++k) changed[from + rng.Below(to - from)] ^= static_cast<char>(1 + rng.Below(255));
    add("random bytes in the body", [rel, changed](const fs::path& root) { WriteBytes(root / rel, changed); },
        /*may_stay_valid=*/!png);  // a jpeg's entropy-coded data has no checksum
  }
  {
    std::string changed = bytes;
    const size_t at = png ? rng.Below(33) : rng.Below(3);  // png: signature + IHDR; jpeg: the SOI marker
    changed[at] ^= static_cast<char>(1 + rng.Below(255));
    add(StrCat("header byte ", at, " flipped"), [rel, changed](const fs::path& root) { WriteBytes(root / rel, changed); });
  }
  for (uint32_t side : png ? std::vector<uint32_t>{100000, 20000} : std::vector<uint32_t>{60000}) {
    const std::string claimed = WithClaimedSize(bytes, side, side);
    add(StrCat("header claims ", side, " x ", side, " pixels"),
        [rel, claimed](const fs::path& root) { WriteBytes(root / rel, claimed); }, false, std::to_string(side));
  }
  add("a folder where the file should be", [rel](const fs::path& root) { ReplaceByFolder(root / rel); });
  if (t.kind == FileKind::kDepthImage) {
    add("8-bit instead of 16-bit", [rel](const fs::path& root) {
      Reencode(root / rel, [](const cv::Mat& m) {
        cv::Mat out;
        m.convertTo(out, CV_8U, 1.0 / 256);
        return out;
      });
    });
  }
  if (t.kind == FileKind::kDepthImage || t.kind == FileKind::kMaskImage) {
    add("3 channels instead of 1", [rel](const fs::path& root) {
      Reencode(root / rel, [](const cv::Mat& m) {
        cv::Mat out;
        cv::merge(std::vector<cv::Mat>{m, m, m}, out);
        return out;
      });
    });
  }
  if (t.size_checked) {
    add("another size than the frame's other images", [rel](const fs::path& root) {
      Reencode(root / rel, [](const cv::Mat& m) {
        cv::Mat out;
        cv::resize(m, out, cv::Size(m.cols + 3, m.rows + 2), 0, 0, cv::INTER_NEAREST);
        return out;
      });
    });
  }
}

void AddNumberCases(const FileTarget& t, const fs::path& pristine, Rng& rng, std::vector<Case>& cases) {
  const std::string text = ReadBytes(pristine / t.rel);
  std::vector<Token> tokens = NumericTokens(text);
  const size_t used = t.used_numbers < 0 ? tokens.size() : std::min<size_t>(tokens.size(), t.used_numbers);
  const fs::path rel = t.rel;
  auto add = [&](const std::string& what, const std::string& changed, bool may_stay_valid = false) {
    Case c;
    c.name = t.rel.string() + ": " + what;
    c.rel = rel;
    c.apply = [rel, changed](const fs::path& root) { WriteBytes(root / rel, changed); };
    c.may_stay_valid = may_stay_valid;
    cases.push_back(std::move(c));
  };
  auto replaced = [&](size_t k, const std::string& by) {
    return text.substr(0, tokens[k].begin) + by + text.substr(tokens[k].end);
  };
  add("empty file", "");
  if (used == 0) return;
  for (int n = 0; n < 2; ++n) {
    size_t k = used > 1 ? 1 + rng.Below(used - 1) : 0;
    while (std::count(t.also_valid_counts.begin(), t.also_valid_counts.end(), k) > 0) k = k > 1 ? k - 1 : k + 1;
    add(StrCat("truncated before number ", k + 1), text.substr(0, tokens[k].begin));
  }
  for (const char* bad : {"nan", "inf", "-inf", "1e999"}) {
    const size_t k = rng.Below(used);
    add(StrCat("number ", k + 1, " is ", bad), replaced(k, bad));
  }
  {
    const size_t k = rng.Below(used);
    add(StrCat("number ", k + 1, " missing"), replaced(k, ""));
  }
  {
    const size_t k = rng.Below(used);
    add(StrCat("number ", k + 1, " is garbage"), replaced(k, "1.5x"));
  }
  {
    std::string changed = text;
    for (int n = 0; n < 2; ++n) {
      const Token& tok = tokens[rng.Below(used)];
      changed[tok.begin + rng.Below(tok.end - tok.begin)] = NonNumberByte(rng);
    }
    add("random bytes in its numbers", changed);
  }
  cases.push_back(FolderCase(t));
}

void AddListCases(const FileTarget& t, const fs::path& pristine, Rng& rng, std::vector<Case>& cases) {
  const std::string text = ReadBytes(pristine / t.rel);
  const std::vector<std::string> lines = Lines(text);
  const fs::path rel = t.rel;
  auto add = [&](const std::string& what, const std::string& changed, std::vector<std::string> also = {}) {
    Case c;
    c.name = t.rel.string() + ": " + what;
    c.rel = rel;
    c.apply = [rel, changed](const fs::path& root) { WriteBytes(root / rel, changed); };
    c.also_names = std::move(also);
    cases.push_back(std::move(c));
  };
  add("empty file", "");
  if (lines.empty()) return;
  {
    const size_t k = rng.Below(lines.size());
    std::vector<std::string> cut(lines.begin(), lines.begin() + static_cast<std::ptrdiff_t>(k));
    const std::string half = lines[k].substr(0, lines[k].size() / 2);
    add(StrCat("truncated in line ", k + 1), JoinLines(cut) + half);
  }
  {
    const size_t k = rng.Below(lines.size());
    std::vector<std::string> changed = lines;
    const std::string missing =
        t.lines_name_files ? (fs::path(lines[k]).parent_path() / "missing_frame.png").string() : lines[k] + "_missing";
    changed[k] = missing;
    add(StrCat("line ", k + 1, " names a missing ", t.lines_name_files ? "file" : "folder"), JoinLines(changed), {missing});
  }
  if (t.lines_name_files) {
    const size_t k = rng.Below(lines.size());
    std::vector<std::string> changed = lines;
    changed[k] = fs::path(lines[k]).parent_path().string();  // an existing folder
    add(StrCat("line ", k + 1, " names a folder"), JoinLines(changed), {changed[k]});
    std::vector<std::string> fewer = lines;
    fewer.erase(fewer.begin() + static_cast<std::ptrdiff_t>(rng.Below(fewer.size())));
    add("a line removed", JoinLines(fewer));
  }
  {
    std::string changed = text;
    const size_t k = rng.Below(lines.size());
    size_t start = 0;
    for (size_t i = 0; i < k; ++i) start += lines[i].size() + 1;
    for (int n = 0; n < 3 && !lines[k].empty(); ++n) changed[start + rng.Below(lines[k].size())] = NonNumberByte(rng);
    add(StrCat("random bytes in line ", k + 1), changed);
  }
  cases.push_back(FolderCase(t));
}

// TUM's timestamped lists: what a recording's files meet (lines cut or unparsable, a missing file,
// timestamps out of order or repeated) and, for groundtruth.txt, NaN and non-unit quaternions.
void AddTimestampListCases(const FileTarget& t, const fs::path& pristine, Rng& rng, std::vector<Case>& cases) {
  const std::vector<std::string> lines = Lines(ReadBytes(pristine / t.rel));
  std::vector<size_t> data;  // the lines that are not comments
  for (size_t i = 0; i < lines.size(); ++i)
    if (!lines[i].empty() && lines[i][0] != '#') data.push_back(i);
  const fs::path rel = t.rel;
  auto add = [&](const std::string& what, const std::vector<std::string>& changed, bool may_stay_valid,
                 std::vector<std::string> also = {}) {
    Case c;
    c.name = t.rel.string() + ": " + what;
    c.rel = rel;
    const std::string text = JoinLines(changed);
    c.apply = [rel, text](const fs::path& root) { WriteBytes(root / rel, text); };
    c.may_stay_valid = may_stay_valid;
    c.also_names = std::move(also);
    cases.push_back(std::move(c));
  };
  add("empty file", {}, false);
  if (data.size() < 2) return;
  auto fields = [](const std::string& line) {
    std::vector<std::string> f;
    std::istringstream in(line);
    for (std::string w; in >> w;) f.push_back(w);
    return f;
  };
  auto join = [](const std::vector<std::string>& f) {
    std::string s;
    for (size_t i = 0; i < f.size(); ++i) s += (i ? " " : "") + f[i];
    return s;
  };
  const size_t k = data[rng.Below(data.size())];
  {
    std::vector<std::string> changed = lines;
    changed[k] = lines[k].substr(0, lines[k].size() / 2);
    // A cut line may still parse (a pose line cut after its timestamp is short; a file name cut names
    // another file): an error naming the list or a skip naming it or the file the cut line now names.
    std::vector<std::string> also = {t.rel.filename().string()};
    const std::vector<std::string> cut_fields = fields(changed[k]);
    if (!t.timestamp_pose_lines && cut_fields.size() >= 2) also.push_back(cut_fields.back());
    add(StrCat("line ", k + 1, " cut in half"), changed, false, also);
  }
  {
    std::vector<std::string> changed = lines;
    std::vector<std::string> f = fields(lines[k]);
    f[0] = std::string("t") + f[0] + NonNumberByte(rng);
    changed[k] = join(f);
    add(StrCat("line ", k + 1, ": unparsable timestamp"), changed, false);
  }
  {
    // Two data lines swapped: the reader may sort them (then the recording reads as it was) or refuse.
    std::vector<std::string> changed = lines;
    std::swap(changed[data[0]], changed[data[1]]);
    add("timestamps out of order", changed, true);
  }
  {
    // A timestamp repeated (with another value): refused, skipped or associated once; never a crash.
    std::vector<std::string> changed = lines;
    std::vector<std::string> f0 = fields(lines[data[0]]), f1 = fields(lines[data[1]]);
    f1[0] = f0[0];
    changed[data[1]] = join(f1);
    add("a duplicate timestamp", changed, true);
  }
  if (!t.timestamp_pose_lines) {
    std::vector<std::string> changed = lines;
    std::vector<std::string> f = fields(lines[k]);
    const std::string missing = (fs::path(f.back()).parent_path() / "missing_frame.png").string();
    f.back() = missing;
    changed[k] = join(f);
    add(StrCat("line ", k + 1, " names a missing file"), changed, false, {missing});
    return;
  }
  {
    // Every pose NaN: no frame has a usable pose (a frame without one is skipped or refused, naming the file).
    std::vector<std::string> changed = lines;
    for (size_t i : data) {
      std::vector<std::string> f = fields(lines[i]);
      if (f.size() >= 8) f[4] = "nan";
      changed[i] = join(f);
    }
    add("every quaternion NaN", changed, false);
  }
  {
    // Quaternions three times unit length: normalised (valid) or refused naming the file.
    std::vector<std::string> changed = lines;
    for (size_t i : data) {
      std::vector<std::string> f = fields(lines[i]);
      for (size_t j = 4; j < 8 && j < f.size(); ++j) f[j] = StrCat(3.0 * std::stod(f[j]));
      changed[i] = join(f);
    }
    add("quaternions of length 3", changed, true);
  }
  {
    std::vector<std::string> changed = lines;
    std::vector<std::string> f = fields(lines[k]);
    f.resize(std::min<size_t>(f.size(), 5));
    changed[k] = join(f);
    add(StrCat("line ", k + 1, ": too few values"), changed, false);
  }
}

// A spdlog sink that keeps the text of warnings and errors.
class CaptureSink : public spdlog::sinks::base_sink<std::mutex> {
 public:
  std::string Text() {
    std::lock_guard<std::mutex> lock(mutex_);
    return text_;
  }
  void Clear() {
    std::lock_guard<std::mutex> lock(mutex_);
    text_.clear();
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    if (msg.level >= spdlog::level::warn) text_.append(msg.payload.data(), msg.payload.size()).append("\n");
  }
  void flush_() override {}

 private:
  std::string text_;
};

std::string Shorten(std::string s) {
  if (s.size() > 400) s = s.substr(0, 400) + "...";
  return s;
}

}  // namespace

std::vector<Case> MakeCases(const std::vector<FileTarget>& targets, const fs::path& pristine_root, uint64_t seed) {
  Rng rng(seed);
  std::vector<Case> cases;
  for (const FileTarget& t : targets) {
    switch (t.kind) {
      case FileKind::kColourImage:
      case FileKind::kDepthImage:
      case FileKind::kMaskImage: AddImageCases(t, pristine_root, rng, cases); break;
      case FileKind::kNumbers: AddNumberCases(t, pristine_root, rng, cases); break;
      case FileKind::kList: AddListCases(t, pristine_root, rng, cases); break;
      case FileKind::kTimestampList: AddTimestampListCases(t, pristine_root, rng, cases); break;
    }
  }
  return cases;
}

const char* OutcomeName(Outcome outcome) {
  switch (outcome) {
    case Outcome::kError: return "errors naming the file";
    case Outcome::kSkip: return "skips with a warning naming the file";
    case Outcome::kValid: return "read as valid";
    case Outcome::kFailure: return "failures";
  }
  return "?";
}

bool NamesFile(const std::string& message, const Case& c, const fs::path& root) {
  std::vector<std::string> names = {(root / c.rel).string(), c.rel.string()};
  if (c.rel.has_parent_path()) names.push_back((c.rel.parent_path().filename() / c.rel.filename()).string());
  names.insert(names.end(), c.also_names.begin(), c.also_names.end());
  for (const std::string& n : names)
    if (!n.empty() && message.find(n) != std::string::npos) return true;
  return false;
}

bool Verbose() {
  const char* v = std::getenv("RAYFUSION_FUZZ_VERBOSE");
  return v != nullptr && std::string(v) == "1";
}

void Tally::Add(const Case& c, const Result& r) {
  if (Verbose()) std::cout << "  " << OutcomeName(r.outcome) << ": " << c.name << " -> " << r.detail << "\n";
  ++cases_;
  ++counts_[r.outcome];
  if (r.outcome == Outcome::kFailure) failures_.push_back(c.name + " -> " + r.detail);
}

int64_t Tally::count(Outcome o) const {
  auto it = counts_.find(o);
  return it == counts_.end() ? 0 : it->second;
}

std::string Tally::Summary(const std::string& what) const {
  std::string out = StrCat("fuzz ", what, ": ", cases_, " cases: ");
  for (Outcome o : {Outcome::kError, Outcome::kSkip, Outcome::kValid, Outcome::kFailure})
    out += StrCat(count(o), " ", OutcomeName(o), o == Outcome::kFailure ? "" : ", ");
  return out;
}

void ReportTallies(const Tally& tally, const std::string& what, const Tally& children, const std::string& children_what,
                   const std::string& child_prefix) {
  std::cout << tally.Summary(what) << "\n" << children.Summary(children_what) << std::endl;
  for (const std::string& f : tally.failures()) ADD_FAILURE() << f;
  for (const std::string& f : children.failures()) ADD_FAILURE() << child_prefix << f;
}

void ResetCopy(const fs::path& pristine, const fs::path& root) {
  fs::remove_all(root);
  fs::copy(pristine, root, fs::copy_options::recursive);
}

struct LogCapture::Impl {
  std::shared_ptr<CaptureSink> sink = std::make_shared<CaptureSink>();
  std::shared_ptr<spdlog::logger> previous = spdlog::default_logger();
};

LogCapture::LogCapture() : impl_(std::make_unique<Impl>()) {
  auto logger = std::make_shared<spdlog::logger>("fuzz_capture", impl_->sink);
  logger->set_level(spdlog::level::warn);
  spdlog::set_default_logger(logger);
}

LogCapture::~LogCapture() { spdlog::set_default_logger(impl_->previous); }

std::string LogCapture::Text() const { return impl_->sink->Text(); }

void LogCapture::Clear() { impl_->sink->Clear(); }

Result RunInProcess(const Case& c, const fs::path& root, const std::function<std::vector<std::string>()>& load,
                    double max_seconds) {
  LogCapture log;
  const auto start = std::chrono::steady_clock::now();
  Result r;
  std::vector<std::string> notes;
  bool threw = false;
  try {
    notes = load();
  } catch (const Error& e) {
    threw = true;
    const std::string msg = e.what();
    if (!NamesFile(msg, c, root)) {
      r = {Outcome::kFailure, "error does not name the file: " + Shorten(msg)};
    } else if (!c.must_mention.empty() && msg.find(c.must_mention) == std::string::npos) {
      r = {Outcome::kFailure, "error does not state what the header claims (" + c.must_mention + "): " + Shorten(msg)};
    } else {
      r = {Outcome::kError, Shorten(msg)};
    }
  } catch (const std::exception& e) {
    threw = true;
    r = {Outcome::kFailure, StrCat("not a rayfusion::Error (", typeid(e).name(), "): ", Shorten(e.what()))};
  } catch (...) {
    threw = true;
    r = {Outcome::kFailure, "an exception of unknown type"};
  }
  if (!threw) {
    std::string said = log.Text();
    for (const std::string& n : notes) said += n + "\n";
    if (NamesFile(said, c, root)) {
      r = {Outcome::kSkip, Shorten(said)};
    } else if (c.may_stay_valid) {
      r = {Outcome::kValid, ""};
    } else {
      r = {Outcome::kFailure, "read without an error or a warning naming the file" +
                                  (said.empty() ? std::string() : "; it said: " + Shorten(said))};
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (seconds > max_seconds) r = {Outcome::kFailure, StrCat("took ", seconds, " s (limit ", max_seconds, " s); ", r.detail)};
  return r;
}

std::string RayfusionBinary() {
  const char* dir = std::getenv("RAYFUSION_BINARY_DIR");
  return ((dir != nullptr ? fs::path(dir) : testing::SourceDir() / "build") / "rayfusion").string();
}

Result RunChild(const Case& c, const fs::path& root, const std::vector<std::string>& args, double timeout_s,
                uint64_t address_space_bytes) {
  testing::TempDir out_dir;
  SubprocessOptions options;
  options.argv = {RayfusionBinary()};
  options.argv.insert(options.argv.end(), args.begin(), args.end());
  options.output_path = (out_dir / "output.txt").string();
  options.address_space_limit_bytes = address_space_bytes;
  options.env = {{"OMP_NUM_THREADS", "1"}};
  Subprocess child(options);
  std::optional<ExitStatus> status = child.WaitFor(timeout_s);
  if (!status) {
    child.Signal(SIGKILL);
    child.WaitFor(-1);
    return {Outcome::kFailure, StrCat("still running after ", timeout_s, " s (killed)")};
  }
  const std::string output = ReadBytes(out_dir / "output.txt");
  const std::string where = " [" + Shorten(output) + "]";
  if (status->signal != 0) return {Outcome::kFailure, status->Describe() + where};
  for (const char* bad : {"terminate called", "Aborted", "Segmentation fault", "core dumped"})
    if (output.find(bad) != std::string::npos) return {Outcome::kFailure, StrCat("output says '", bad, "'", where)};
  if (status->code == 1) {
    if (output.find("error:") == std::string::npos) return {Outcome::kFailure, "exit 1 without an error line" + where};
    if (!NamesFile(output, c, root)) return {Outcome::kFailure, "exit 1, the error does not name the file" + where};
    if (!c.must_mention.empty() && output.find(c.must_mention) == std::string::npos)
      return {Outcome::kFailure, "exit 1, the error does not state what the header claims" + where};
    return {Outcome::kError, ""};
  }
  if (status->code == 0) {
    if (NamesFile(output, c, root)) return {Outcome::kSkip, ""};
    if (c.may_stay_valid) return {Outcome::kValid, ""};
    return {Outcome::kFailure, "exit 0 without a warning naming the file" + where};
  }
  return {Outcome::kFailure, status->Describe() + where};
}

namespace {
uint64_t VirtualMemoryBytes() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmSize:", 0) == 0) return std::stoull(line.substr(7)) * 1024;
  return 0;
}
}  // namespace

ScopedMemoryBound::ScopedMemoryBound(uint64_t extra_bytes) {
  rlimit limit{};
  const uint64_t now = VirtualMemoryBytes();
  if (now == 0 || ::getrlimit(RLIMIT_AS, &limit) != 0) return;
  previous_soft_ = limit.rlim_cur;
  limit.rlim_cur = std::min<uint64_t>(now + extra_bytes, limit.rlim_max);
  set_ = ::setrlimit(RLIMIT_AS, &limit) == 0;
}

ScopedMemoryBound::~ScopedMemoryBound() {
  if (!set_) return;
  rlimit limit{};
  ::getrlimit(RLIMIT_AS, &limit);
  limit.rlim_cur = previous_soft_;
  ::setrlimit(RLIMIT_AS, &limit);
}

}  // namespace rayfusion::fuzz
