#include "eval/metrics_record.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iterator>
#include <limits>
#include <sstream>
#include <tuple>

#include "core/error.h"
#include "core/file_util.h"
#include "core/system_info.h"

namespace rayfusion {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The metrics of a validation record, a per_frame.csv row and a distance band: the per_row fields, which
// lead kDepthMetricFields (delta2 and delta3 are in metrics.json only).
constexpr size_t CountRowMetrics() {
  size_t n = 0;
  while (n < std::size(kDepthMetricFields) && kDepthMetricFields[n].per_row) ++n;
  return n;
}
constexpr size_t kRowMetrics = CountRowMetrics();
static_assert([] {
  for (size_t i = kRowMetrics; i < std::size(kDepthMetricFields); ++i)
    if (kDepthMetricFields[i].per_row) return false;
  return true;
}(), "the per_row metrics must lead kDepthMetricFields");

struct ReconstructionField {
  const char* key;
  double ReconstructionMetrics::*value;
  bool distance;  // null reads back as +infinity (nothing reconstructed); a fraction's null as NaN
};

constexpr ReconstructionField kReconstructionFields[] = {
    {"accuracy_m", &ReconstructionMetrics::accuracy_m, true}, {"completeness_m", &ReconstructionMetrics::completeness_m, true},
    {"chamfer_m", &ReconstructionMetrics::chamfer_m, true},   {"precision", &ReconstructionMetrics::precision, false},
    {"recall", &ReconstructionMetrics::recall, false},        {"fscore", &ReconstructionMetrics::fscore, false}};

constexpr std::pair<const char*, int64_t ReconstructionMetrics::*> kReconstructionCounts[] = {
    {"pred_points", &ReconstructionMetrics::pred_points},
    {"gt_points", &ReconstructionMetrics::gt_points},
    {"pred_vertices", &ReconstructionMetrics::pred_vertices},
    {"gt_vertices", &ReconstructionMetrics::gt_vertices}};

// The counts of a sequence's block and the settings of the reconstruction block, each key once for the writer
// and the reader.
constexpr std::pair<const char*, int64_t SequenceReconstruction::*> kSequenceCounts[] = {
    {"frames_integrated", &SequenceReconstruction::frames_integrated},
    {"frames_without_pose", &SequenceReconstruction::frames_without_pose},
    {"frames_without_gt", &SequenceReconstruction::frames_without_gt}};
constexpr std::pair<const char*, double TsdfOptions::*> kTsdfSettings[] = {
    {"voxel_size_m", &TsdfOptions::voxel_size_m},
    {"truncation_m", &TsdfOptions::truncation_m},
    {"max_depth_m", &TsdfOptions::max_depth_m},
    {"fscore_threshold_m", &TsdfOptions::fscore_threshold_m},
    {"downsample_m", &TsdfOptions::downsample_m}};

constexpr const char* kReconstructionConvention =
    "points = mesh vertices thinned on a downsample_m grid; accuracy = mean pred->GT distance, completeness = "
    "mean GT->pred, chamfer = their mean, precision / recall = fraction of pred / GT points closer than "
    "fscore_threshold_m, F = 2PR/(P+R); mean = average over scored sequences; null distance = nothing "
    "reconstructed; frames without a valid pose are not integrated";

// JSON has no infinity: a value that is infinite or undefined is null.
json Number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// Typed reads of optional fields: a missing key keeps `out`; a field of another type is an error naming
// `source` and the key.
class FieldReader {
 public:
  FieldReader(const json& j, std::string source) : j_(j), source_(std::move(source)) {
    RAYFUSION_CHECK(j_.is_object(), source_, ": not a metrics record (a JSON object expected, got ", j_.type_name(), ")");
  }
  bool Has(const char* key) const { return j_.contains(key); }
  const json& At(const char* key) const { return j_.at(key); }
  const std::string& source() const { return source_; }

  void Number(const char* key, double& out, double null_value = std::numeric_limits<double>::quiet_NaN()) const {
    if (!Has(key)) return;
    const json& v = j_.at(key);
    if (v.is_null()) {
      out = null_value;
      return;
    }
    Expect(v.is_number(), key, "a number");
    out = v.get<double>();
  }
  void Integer(const char* key, int64_t& out) const {
    if (!Has(key)) return;
    Expect(j_.at(key).is_number(), key, "a number");
    out = j_.at(key).get<int64_t>();
  }
  void Bool(const char* key, bool& out) const {
    if (!Has(key)) return;
    Expect(j_.at(key).is_boolean(), key, "true or false");
    out = j_.at(key).get<bool>();
  }
  void String(const char* key, std::string& out) const {
    if (!Has(key)) return;
    Expect(j_.at(key).is_string(), key, "a string");
    out = j_.at(key).get<std::string>();
  }
  void Strings(const char* key, std::vector<std::string>& out) const {
    if (!Has(key)) return;
    const json& v = j_.at(key);
    Expect(v.is_array(), key, "a list of strings");
    out.clear();
    for (const auto& s : v) {
      Expect(s.is_string(), key, "a list of strings");
      out.push_back(s.get<std::string>());
    }
  }
  // A nested object, read with a source that names the path to it.
  FieldReader Object(const char* key) const {
    Expect(j_.at(key).is_object(), key, "an object");
    return FieldReader(j_.at(key), StrCat(source_, ": ", key));
  }
  void Expect(bool ok, const char* key, const char* what) const {
    RAYFUSION_CHECK(ok, source_, ": '", key, "' is ", j_.at(key).type_name(), ", expected ", what);
  }

 private:
  const json& j_;
  std::string source_;
};

json ReconstructionMetricsToJson(const ReconstructionMetrics& m) {
  json j = json::object();
  for (const auto& f : kReconstructionFields) j[f.key] = Number(m.*f.value);
  for (const auto& [key, value] : kReconstructionCounts) j[key] = m.*value;
  return j;
}

ReconstructionMetrics ReconstructionMetricsFromJson(const FieldReader& r) {
  ReconstructionMetrics m;
  for (const auto& f : kReconstructionFields)
    r.Number(f.key, m.*f.value, f.distance ? std::numeric_limits<double>::infinity() : std::numeric_limits<double>::quiet_NaN());
  for (const auto& [key, value] : kReconstructionCounts) r.Integer(key, m.*value);
  return m;
}

json SequenceToJson(const SequenceReconstruction& s) {
  json j = {{"sequence", s.sequence_id}, {"time_s", s.time_s}};
  for (const auto& [key, value] : kSequenceCounts) j[key] = s.*value;
  if (s.error.empty()) {
    j.update(ReconstructionMetricsToJson(s.metrics));
  } else {
    j["error"] = s.error;
  }
  if (!s.pred_mesh.empty()) {
    j["pred_mesh"] = s.pred_mesh.string();
    j["gt_mesh"] = s.gt_mesh.string();
  }
  return j;
}

SequenceReconstruction SequenceFromJson(const FieldReader& r) {
  SequenceReconstruction s;
  r.String("sequence", s.sequence_id);
  for (const auto& [key, value] : kSequenceCounts) r.Integer(key, s.*value);
  r.Number("time_s", s.time_s);
  r.String("error", s.error);
  if (s.error.empty()) s.metrics = ReconstructionMetricsFromJson(r);
  std::string pred, gt;
  r.String("pred_mesh", pred);
  r.String("gt_mesh", gt);
  s.pred_mesh = pred;
  s.gt_mesh = gt;
  return s;
}

json ReconstructionToJson(const ReconstructionRecord& rec) {
  json sequences = json::array();
  for (const auto& s : rec.sequences) sequences.push_back(SequenceToJson(s));
  json j = {{"mean", ReconstructionMetricsToJson(rec.mean)},
            {"sequences_scored", rec.sequences_scored},
            {"sequences", sequences},
            {"mask_pred_to_gt", rec.options.mask_pred_to_gt},
            {"convention", kReconstructionConvention},
            {"open3d_version", rec.open3d_version},
            {"time_s", rec.time_s}};
  for (const auto& [key, value] : kTsdfSettings) j[key] = rec.options.*value;
  json& units = j["units"];
  for (const auto& f : kReconstructionFields) units[f.key] = f.distance ? "m" : "fraction";
  return j;
}

ReconstructionRecord ReconstructionFromJson(const FieldReader& r) {
  ReconstructionRecord rec;
  if (r.Has("mean")) rec.mean = ReconstructionMetricsFromJson(r.Object("mean"));
  r.Integer("sequences_scored", rec.sequences_scored);
  if (r.Has("sequences")) {
    r.Expect(r.At("sequences").is_array(), "sequences", "a list");
    for (size_t i = 0; i < r.At("sequences").size(); ++i)
      rec.sequences.push_back(SequenceFromJson(FieldReader(r.At("sequences")[i], StrCat(r.source(), ": sequences[", i, "]"))));
  }
  for (const auto& [key, value] : kTsdfSettings) r.Number(key, rec.options.*value);
  r.Bool("mask_pred_to_gt", rec.options.mask_pred_to_gt);
  r.String("open3d_version", rec.open3d_version);
  r.Number("time_s", rec.time_s);
  return rec;
}

// "m, 1/m" (a validation record's units) -> {"m", "1/m"}.
std::pair<std::string, std::string> SplitUnits(const std::string& units) {
  const size_t comma = units.find(',');
  std::string inverse = comma == std::string::npos ? "" : units.substr(comma + 1);
  inverse.erase(0, inverse.find_first_not_of(' '));
  return {units.substr(0, comma), inverse};
}

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream in(line);
  while (std::getline(in, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

}  // namespace

const char* MetricKey(DepthMetric metric) {
  for (const auto& f : kDepthMetricFields)
    if (f.metric == metric) return f.key;
  Fail("MetricKey: unknown metric ", static_cast<int>(metric));
}

MetricsRecord MakeMetricsRecord(const EvaluationResult& result, const MetricOptions& metric) {
  MetricsRecord r;
  r.distance_unit = metric.DistanceUnit();
  r.inverse_unit = metric.InverseUnit();
  r.peak_rss_mib = PeakResidentMemoryMiB();
  r.method = result.method;
  r.depth = result.mean;
  r.frames = result.frames;
  r.time_per_frame_s = result.mean_time_s;
  r.notes = result.notes;
  r.depth_min_m = metric.depth_min_m;
  r.depth_max_m = metric.depth_max_m;
  r.bands = result.bands;
  return r;
}

ReconstructionRecord MakeReconstructionRecord(const std::vector<SequenceReconstruction>& sequences,
                                              const TsdfOptions& options, const fs::path& eval_dir) {
  ReconstructionRecord rec;
  rec.mean = MeanReconstructionMetrics(sequences);
  rec.options = options;
  rec.open3d_version = Open3DVersion();
  for (SequenceReconstruction s : sequences) {
    if (s.error.empty()) ++rec.sequences_scored;
    if (!s.pred_mesh.empty()) {
      s.pred_mesh = fs::relative(s.pred_mesh, eval_dir);
      s.gt_mesh = fs::relative(s.gt_mesh, eval_dir);
    }
    rec.time_s += s.time_s;
    rec.sequences.push_back(std::move(s));
  }
  return rec;
}

json MetricsRecordToJson(const MetricsRecord& r, MetricsLayout layout) {
  const DepthMetrics& m = r.depth;
  if (layout == MetricsLayout::kInference)
    return {{"mae_m", m.mae}, {"rmse_m", m.rmse}, {"frames", r.frames}};
  json j = json::object();
  const bool evaluation = layout == MetricsLayout::kEvaluation;
  for (size_t i = 0; i < (evaluation ? std::size(kDepthMetricFields) : kRowMetrics); ++i)
    j[kDepthMetricFields[i].key] = m.*kDepthMetricFields[i].value;
  j["frames"] = r.frames;
  if (!evaluation) {
    j["units"] = r.distance_unit + ", " + r.inverse_unit;
    return j;
  }
  j["method"] = r.method;
  json units = json::object();
  for (const auto& f : kDepthMetricFields) {
    if (f.unit == DepthMetricField::Unit::kDistance) units[f.key] = r.distance_unit;
    if (f.unit == DepthMetricField::Unit::kInverseDistance) units[f.key] = r.inverse_unit;
  }
  j["units"] = std::move(units);
  j["eval_range_m"] = {r.depth_min_m, r.depth_max_m};
  if (!r.bands.empty()) {
    json bands = json::array();
    for (const DistanceBandMetrics& band : r.bands) {
      json b = {{"range_m", {band.min_m, band.max_m}}};
      for (size_t i = 0; i < kRowMetrics; ++i) b[kDepthMetricFields[i].key] = Number(band.mean.*kDepthMetricFields[i].value);
      b["frames"] = band.frames;
      b["valid_pixels"] = band.mean.valid_pixels;
      bands.push_back(std::move(b));
    }
    j["distance_bands"] = std::move(bands);
  }
  j["time_per_frame_s"] = r.time_per_frame_s;
  j["peak_rss_mib"] = r.peak_rss_mib;
  j["notes"] = r.notes;
  j["data_notes"] = r.data_notes;
  if (r.reconstruction) j["reconstruction"] = ReconstructionToJson(*r.reconstruction);
  return j;
}

bool HasDepthMetrics(const json& j) { return j.is_object() && j.contains(MetricKey(DepthMetric::kMae)); }

MetricsRecord MetricsRecordFromJson(const json& j, const std::string& source) {
  const FieldReader r(j, source);
  MetricsRecord rec;
  r.String("method", rec.method);
  for (const auto& f : kDepthMetricFields) r.Number(f.key, rec.depth.*f.value);
  r.Integer("frames", rec.frames);
  if (r.Has("units") && r.At("units").is_string()) {
    std::tie(rec.distance_unit, rec.inverse_unit) = SplitUnits(r.At("units").get<std::string>());
  } else if (r.Has("units")) {
    const FieldReader units = r.Object("units");
    units.String("mae", rec.distance_unit);
    units.String("imae", rec.inverse_unit);
  }
  if (r.Has("eval_range_m")) {
    const json& range = r.At("eval_range_m");
    r.Expect(range.is_array() && range.size() == 2 && range[0].is_number() && range[1].is_number(), "eval_range_m",
             "[min, max] in metres");
    rec.depth_min_m = range[0].get<double>();
    rec.depth_max_m = range[1].get<double>();
  }
  if (r.Has("distance_bands")) {
    r.Expect(r.At("distance_bands").is_array(), "distance_bands", "a list");
    for (size_t i = 0; i < r.At("distance_bands").size(); ++i) {
      const FieldReader b(r.At("distance_bands")[i], StrCat(source, ": distance_bands[", i, "]"));
      DistanceBandMetrics band;
      b.Expect(b.Has("range_m") && b.At("range_m").is_array() && b.At("range_m").size() == 2 &&
                   b.At("range_m")[0].is_number() && b.At("range_m")[1].is_number(),
               "range_m", "[min, max] in metres");
      band.min_m = b.At("range_m")[0].get<double>();
      band.max_m = b.At("range_m")[1].get<double>();
      for (size_t k = 0; k < kRowMetrics; ++k) b.Number(kDepthMetricFields[k].key, band.mean.*kDepthMetricFields[k].value);
      b.Integer("frames", band.frames);
      b.Integer("valid_pixels", band.mean.valid_pixels);
      rec.bands.push_back(band);
    }
  }
  r.Number("time_per_frame_s", rec.time_per_frame_s);
  r.Number("peak_rss_mib", rec.peak_rss_mib);
  r.Strings("notes", rec.notes);
  r.Strings("data_notes", rec.data_notes);
  if (r.Has("reconstruction")) rec.reconstruction = ReconstructionFromJson(r.Object("reconstruction"));
  return rec;
}

void WriteMetricsRecord(const fs::path& path, const MetricsRecord& record) {
  AtomicWriteFile(path, MetricsRecordToJson(record, MetricsLayout::kEvaluation).dump(2) + "\n");
}

MetricsRecord ReadMetricsRecord(const fs::path& path) {
  json j;
  try {
    j = json::parse(ReadTextFile(path));
  } catch (const json::exception& e) {
    Fail(path.string(), ": not valid JSON: ", e.what());
  }
  return MetricsRecordFromJson(j, path.string());
}

std::string PerFrameCsv(const std::vector<FrameResult>& frames) {
  std::string csv = "sequence,frame,index,fused,sparse_points,valid_pixels";
  for (size_t i = 0; i < kRowMetrics; ++i) csv += StrCat(",", kDepthMetricFields[i].key);
  csv += ",time_s\n";
  for (const auto& f : frames) {
    csv += StrCat(f.sequence_id, ",", f.frame_id, ",", f.index, ",", f.fused ? 1 : 0, ",", f.sparse_points, ",",
                  f.metrics.valid_pixels);
    for (size_t i = 0; i < kRowMetrics; ++i) csv += StrCat(",", f.metrics.*kDepthMetricFields[i].value);
    csv += StrCat(",", f.time_s, "\n");
  }
  return csv;
}

std::vector<FrameResult> ReadPerFrameCsv(const fs::path& path) {
  const std::vector<std::string> lines = ReadLines(path);
  RAYFUSION_CHECK(!lines.empty(), path.string(), ": empty (expected a header line)");
  const std::vector<std::string> header = SplitCsvLine(lines[0]);
  constexpr size_t kAbsent = std::string::npos;
  auto column = [&](const std::string& name, bool required) {
    const auto it = std::find(header.begin(), header.end(), name);
    RAYFUSION_CHECK(it != header.end() || !required, path.string(), ": no column '", name, "' in the header '", lines[0], "'");
    return it == header.end() ? kAbsent : static_cast<size_t>(it - header.begin());
  };
  const size_t seq = column("sequence", true), frame = column("frame", true), index = column("index", true),
               fused = column("fused", true), valid = column("valid_pixels", true),
               sparse = column("sparse_points", false), time = column("time_s", false);
  std::vector<size_t> metrics;
  // MAE and RMSE are required; files of older builds may lack the others.
  for (size_t i = 0; i < kRowMetrics; ++i)
    metrics.push_back(column(kDepthMetricFields[i].key, kDepthMetricFields[i].metric == DepthMetric::kMae ||
                                                            kDepthMetricFields[i].metric == DepthMetric::kRmse));
  std::vector<FrameResult> rows;
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> f = SplitCsvLine(lines[i]);
    RAYFUSION_CHECK(f.size() == header.size(), path.string(), ": line ", i + 1, " has ", f.size(), " fields, the header ",
                    header.size());
    auto number = [&](size_t c) {
      char* end = nullptr;
      const double v = std::strtod(f[c].c_str(), &end);
      RAYFUSION_CHECK(!f[c].empty() && end == f[c].c_str() + f[c].size(), path.string(), ": line ", i + 1, ": '",
                      header[c], "' is '", f[c], "', not a number");
      return v;
    };
    FrameResult r;
    r.sequence_id = f[seq];
    r.frame_id = f[frame];
    r.index = static_cast<int64_t>(number(index));
    r.fused = number(fused) != 0.0;
    r.metrics.valid_pixels = static_cast<int64_t>(number(valid));
    if (sparse != kAbsent) r.sparse_points = static_cast<int64_t>(number(sparse));
    if (time != kAbsent) r.time_s = number(time);
    for (size_t m = 0; m < kRowMetrics; ++m)
      if (metrics[m] != kAbsent) r.metrics.*kDepthMetricFields[m].value = number(metrics[m]);
    rows.push_back(std::move(r));
  }
  return rows;
}

}  // namespace rayfusion
