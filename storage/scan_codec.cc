#include "storage/scan_codec.h"

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace panoloc::storage {
namespace {

constexpr char kSegmentMagic[4] = {'P', 'L', 'S', 'S'};
constexpr char kRawMagic[4] = {'P', 'L', 'R', 'S'};
constexpr size_t kSegmentBytes = 4 * 8 + 4 + 16 * 8 + 2 * 4;  // 172
constexpr size_t kCornerBytes = 2 * 4 + 6 * 8;                // 56

constexpr std::array<uint32_t, 256> MakeCrcTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrcTable = MakeCrcTable();

class Writer {
 public:
  void U8(uint8_t v) { out_.push_back(v); }
  void U16(uint16_t v) { Le(v, 2); }
  void U32(uint32_t v) { Le(v, 4); }
  void I32(int32_t v) { Le(static_cast<uint32_t>(v), 4); }
  void F64(double v) { Le(std::bit_cast<uint64_t>(v), 8); }
  void Bytes(const void* data, size_t n) {
    const auto* p = static_cast<const uint8_t*>(data);
    out_.insert(out_.end(), p, p + n);
  }
  std::vector<uint8_t>& out() { return out_; }

 private:
  void Le(uint64_t v, int n) {
    for (int i = 0; i < n; ++i) out_.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  std::vector<uint8_t> out_;
};

// Bounds-checked little-endian reader; once a read runs past the end it stays failed.
class Reader {
 public:
  explicit Reader(std::span<const uint8_t> data) : data_(data) {}
  bool ok() const { return ok_; }
  size_t remaining() const { return data_.size() - pos_; }

  uint8_t U8() { return static_cast<uint8_t>(Le(1)); }
  uint16_t U16() { return static_cast<uint16_t>(Le(2)); }
  uint32_t U32() { return static_cast<uint32_t>(Le(4)); }
  int32_t I32() { return static_cast<int32_t>(static_cast<uint32_t>(Le(4))); }
  double F64() {
    const double v = std::bit_cast<double>(Le(8));
    if (!std::isfinite(v)) non_finite_ = true;
    return v;
  }
  bool non_finite() const { return non_finite_; }

 private:
  uint64_t Le(int n) {
    if (!ok_ || remaining() < static_cast<size_t>(n)) {
      ok_ = false;
      return 0;
    }
    uint64_t v = 0;
    for (int i = 0; i < n; ++i) v |= static_cast<uint64_t>(data_[pos_ + i]) << (8 * i);
    pos_ += n;
    return v;
  }
  std::span<const uint8_t> data_;
  size_t pos_ = 0;
  bool ok_ = true;
  bool non_finite_ = false;
};

std::vector<uint8_t> Frame(const char (&magic)[4], std::vector<uint8_t> payload) {
  Writer w;
  w.Bytes(magic, 4);
  w.U16(kScanBlobVersion);
  w.U16(0);
  w.U32(static_cast<uint32_t>(payload.size()));
  w.U32(Crc32(payload));
  w.Bytes(payload.data(), payload.size());
  return std::move(w.out());
}

// Checks the header and returns the payload.
absl::StatusOr<std::span<const uint8_t>> Unframe(const char (&magic)[4],
                                                 std::span<const uint8_t> blob) {
  if (blob.size() < kScanBlobHeaderSize) {
    return absl::DataLossError(
        absl::StrCat("truncated: ", blob.size(), " bytes, shorter than the header"));
  }
  if (std::memcmp(blob.data(), magic, 4) != 0) {
    return absl::DataLossError(absl::StrCat("bad magic, expected ", std::string(magic, 4)));
  }
  Reader r(blob.subspan(4, kScanBlobHeaderSize - 4));
  const uint16_t version = r.U16();
  const uint16_t flags = r.U16();
  const uint32_t length = r.U32();
  const uint32_t crc = r.U32();
  if (version == 0) return absl::DataLossError("format version 0");
  if (flags != 0 && version == 1) return absl::DataLossError("unknown flags");
  if (version > kScanBlobVersion) {
    return absl::FailedPreconditionError(absl::StrCat(
        "format version ", version, " is newer than this build (", kScanBlobVersion, ")"));
  }
  const size_t payload_size = blob.size() - kScanBlobHeaderSize;
  if (length != payload_size) {
    return absl::DataLossError(absl::StrCat(length > payload_size ? "truncated" : "oversized",
                                            ": header says ", length, " payload bytes, blob has ",
                                            payload_size));
  }
  std::span<const uint8_t> payload = blob.subspan(kScanBlobHeaderSize);
  if (Crc32(payload) != crc) return absl::DataLossError("checksum mismatch");
  return payload;
}

void WriteSensor(Writer& w, const core::SensorInfo& s) {
  w.F64(s.field_of_view_rad);
  w.F64(s.angular_resolution_rad);
  w.F64(s.min_range_m);
  w.F64(s.max_range_m);
}

core::SensorInfo ReadSensor(Reader& r) {
  core::SensorInfo s;
  s.field_of_view_rad = r.F64();
  s.angular_resolution_rad = r.F64();
  s.min_range_m = r.F64();
  s.max_range_m = r.F64();
  return s;
}

void WriteVec(Writer& w, const Eigen::Vector2d& v) {
  w.F64(v.x());
  w.F64(v.y());
}

Eigen::Vector2d ReadVec(Reader& r) {
  const double x = r.F64();
  const double y = r.F64();
  return {x, y};
}

}  // namespace

uint32_t Crc32(std::span<const uint8_t> data) {
  uint32_t c = 0xFFFFFFFFu;
  for (uint8_t byte : data) c = kCrcTable[(c ^ byte) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::vector<uint8_t> EncodeSegmentScan(const core::SegmentScan& scan) {
  Writer w;
  w.out().reserve(64 + scan.segments.size() * kSegmentBytes + scan.corners.size() * kCornerBytes);
  w.F64(scan.stamp_s);
  w.U8(scan.cyclic ? 1 : 0);
  WriteSensor(w, scan.sensor);
  w.U32(static_cast<uint32_t>(scan.segments.size()));
  for (const core::LineSegment& s : scan.segments) {
    w.F64(s.a_m);
    w.F64(s.alpha_rad);
    w.F64(s.rho_s_rad);
    w.F64(s.rho_e_rad);
    w.I32(s.num_points);
    WriteVec(w, s.mean);
    w.F64(s.covariance(0, 0));
    w.F64(s.covariance(0, 1));
    w.F64(s.covariance(1, 0));
    w.F64(s.covariance(1, 1));
    w.F64(s.lambda1);
    w.F64(s.lambda2);
    WriteVec(w, s.v1);
    WriteVec(w, s.v2);
    WriteVec(w, s.start_point);
    WriteVec(w, s.end_point);
    w.I32(s.first_index);
    w.I32(s.last_index);
  }
  w.U32(static_cast<uint32_t>(scan.corners.size()));
  for (const core::Corner& c : scan.corners) {
    w.I32(c.first_segment);
    w.I32(c.second_segment);
    w.F64(c.alpha_first_rad);
    w.F64(c.alpha_second_rad);
    w.F64(c.r_m);
    w.F64(c.rho_rad);
    WriteVec(w, c.point);
  }
  return Frame(kSegmentMagic, std::move(w.out()));
}

absl::StatusOr<core::SegmentScan> DecodeSegmentScan(std::span<const uint8_t> blob) {
  absl::StatusOr<std::span<const uint8_t>> payload = Unframe(kSegmentMagic, blob);
  if (!payload.ok()) return payload.status();
  Reader r(*payload);
  core::SegmentScan scan;
  scan.stamp_s = r.F64();
  const uint8_t cyclic = r.U8();
  if (cyclic > 1) return absl::DataLossError("bad cyclic flag");
  scan.cyclic = cyclic == 1;
  scan.sensor = ReadSensor(r);
  const uint32_t num_segments = r.U32();
  if (!r.ok() || num_segments > r.remaining() / kSegmentBytes) {
    return absl::DataLossError(absl::StrCat("segment count ", num_segments, " exceeds the blob"));
  }
  scan.segments.resize(num_segments);
  for (core::LineSegment& s : scan.segments) {
    s.a_m = r.F64();
    s.alpha_rad = r.F64();
    s.rho_s_rad = r.F64();
    s.rho_e_rad = r.F64();
    s.num_points = r.I32();
    s.mean = ReadVec(r);
    s.covariance(0, 0) = r.F64();
    s.covariance(0, 1) = r.F64();
    s.covariance(1, 0) = r.F64();
    s.covariance(1, 1) = r.F64();
    s.lambda1 = r.F64();
    s.lambda2 = r.F64();
    s.v1 = ReadVec(r);
    s.v2 = ReadVec(r);
    s.start_point = ReadVec(r);
    s.end_point = ReadVec(r);
    s.first_index = r.I32();
    s.last_index = r.I32();
    if (s.num_points < 2) {
      return absl::DataLossError(absl::StrCat("segment with ", s.num_points, " points"));
    }
  }
  const uint32_t num_corners = r.U32();
  if (!r.ok() || num_corners > r.remaining() / kCornerBytes) {
    return absl::DataLossError(absl::StrCat("corner count ", num_corners, " exceeds the blob"));
  }
  scan.corners.resize(num_corners);
  for (core::Corner& c : scan.corners) {
    c.first_segment = r.I32();
    c.second_segment = r.I32();
    c.alpha_first_rad = r.F64();
    c.alpha_second_rad = r.F64();
    c.r_m = r.F64();
    c.rho_rad = r.F64();
    c.point = ReadVec(r);
    if (c.first_segment < 0 || c.first_segment >= static_cast<int>(num_segments) ||
        c.second_segment < 0 || c.second_segment >= static_cast<int>(num_segments)) {
      return absl::DataLossError("corner segment index out of range");
    }
  }
  if (!r.ok()) return absl::DataLossError("truncated payload");
  if (r.remaining() != 0) {
    return absl::DataLossError(absl::StrCat(r.remaining(), " trailing bytes"));
  }
  if (r.non_finite()) return absl::DataLossError("non-finite value");
  if (absl::Status s = core::Validate(scan.sensor); !s.ok()) {
    return absl::DataLossError(absl::StrCat("invalid sensor: ", s.message()));
  }
  // Bounded values, sample indices and work, as for a SegmentScan from a request.
  if (absl::Status s = core::Validate(scan); !s.ok()) {
    return absl::DataLossError(absl::StrCat("invalid segment scan: ", s.message()));
  }
  return scan;
}

std::vector<uint8_t> EncodeRawScan(const core::Scan& scan) {
  Writer w;
  const size_t n = static_cast<size_t>(scan.size());
  w.out().reserve(64 + n * 17);
  w.F64(scan.stamp_s());
  WriteSensor(w, scan.sensor());
  w.U32(static_cast<uint32_t>(n));
  w.U8(scan.has_amplitudes() ? 1 : 0);
  for (double r : scan.ranges_m()) w.F64(r);
  for (double a : scan.angles_rad()) w.F64(a);
  if (scan.has_amplitudes()) w.Bytes(scan.amplitudes().data(), n);
  return Frame(kRawMagic, std::move(w.out()));
}

absl::StatusOr<core::Scan> DecodeRawScan(std::span<const uint8_t> blob) {
  absl::StatusOr<std::span<const uint8_t>> payload = Unframe(kRawMagic, blob);
  if (!payload.ok()) return payload.status();
  Reader r(*payload);
  const double stamp_s = r.F64();
  const core::SensorInfo sensor = ReadSensor(r);
  const uint32_t n = r.U32();
  const uint8_t has_amplitudes = r.U8();
  if (!r.ok() || has_amplitudes > 1) return absl::DataLossError("bad raw scan header");
  const size_t per_sample = 16 + has_amplitudes;
  if (n > r.remaining() / per_sample || r.remaining() != n * per_sample) {
    return absl::DataLossError(absl::StrCat("sample count ", n, " does not match the blob"));
  }
  std::vector<double> ranges(n), angles(n);
  std::vector<uint8_t> amplitudes(has_amplitudes ? n : 0);
  // Ranges may legitimately be non-finite (no return): read them without the finiteness check.
  for (double& v : ranges) {
    const uint32_t lo = r.U32();
    const uint32_t hi = r.U32();
    v = std::bit_cast<double>(static_cast<uint64_t>(hi) << 32 | lo);
  }
  for (double& v : angles) v = r.F64();
  for (uint8_t& v : amplitudes) v = r.U8();
  if (!r.ok()) return absl::DataLossError("truncated payload");
  absl::StatusOr<core::Scan> scan = core::Scan::Create(sensor, std::move(ranges), std::move(angles),
                                                       std::move(amplitudes), stamp_s);
  if (!scan.ok()) {
    return absl::DataLossError(absl::StrCat("invalid raw scan: ", scan.status().message()));
  }
  return scan;
}

}  // namespace panoloc::storage
