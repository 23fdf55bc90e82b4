// Little binary writer and bounds-checked reader for the engine's state
// snapshot (StereoOdometry::SaveState). Values are stored in the host's byte
// order: a snapshot resumes a session on the same kind of machine, it is not
// an interchange format. The reader never trusts a length it reads: every
// size is checked against the bytes that are left before anything is
// allocated, so a truncated or hostile snapshot is an error, not a crash.
#ifndef VO_CORE_SRC_BYTE_IO_H_
#define VO_CORE_SRC_BYTE_IO_H_

#include <cstdint>
#include <cstring>
#include <opencv2/core.hpp>
#include <string>
#include <type_traits>

#include "absl/strings/string_view.h"

namespace vo::internal {

class ByteWriter {
 public:
  // Writes into `*out` from its start, keeping its capacity: a snapshot a
  // frame would otherwise cost a fresh megabyte of pages each time.
  explicit ByteWriter(std::string* out) : out_(*out) { out_.clear(); }

  template <typename T>
  void Put(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    out_.append(reinterpret_cast<const char*>(&value), sizeof(T));
  }
  // rows, cols, type, then the pixels row by row (any ROI is compacted).
  void PutMat(const cv::Mat& m) {
    Put<int32_t>(m.rows);
    Put<int32_t>(m.cols);
    Put<int32_t>(m.type());
    const size_t row_bytes = m.cols * m.elemSize();
    Put<uint64_t>(static_cast<uint64_t>(row_bytes) * m.rows);
    for (int y = 0; y < m.rows; ++y) out_.append(m.ptr<char>(y), row_bytes);
  }

 private:
  std::string& out_;
};

class ByteReader {
 public:
  explicit ByteReader(absl::string_view in) : in_(in) {}

  // False (and the reader is spent) when fewer than sizeof(T) bytes remain.
  template <typename T>
  bool Get(T* value) {
    static_assert(std::is_trivially_copyable_v<T>);
    if (!ok_ || in_.size() < sizeof(T)) return Fail();
    std::memcpy(value, in_.data(), sizeof(T));
    in_.remove_prefix(sizeof(T));
    return true;
  }
  // A count of items of `item_bytes` each that must fit in what is left.
  bool GetCount(uint64_t item_bytes, uint64_t* count) {
    if (!Get(count)) return false;
    if (item_bytes > 0 && *count > in_.size() / item_bytes) return Fail();
    return true;
  }
  bool GetMat(cv::Mat* m) {
    int32_t rows = 0, cols = 0, type = 0;
    uint64_t bytes = 0;
    if (!Get(&rows) || !Get(&cols) || !Get(&type) || !Get(&bytes)) return false;
    if (rows == 0 || cols == 0) {
      // PutMat writes an empty matrix as 0 x 0 of type CV_8UC1 (cv::Mat()).
      if (rows != 0 || cols != 0 || type != CV_8UC1 || bytes != 0) return Fail();
      *m = cv::Mat();
      return true;
    }
    if (rows < 0 || cols < 0 || rows > (1 << 16) || cols > (1 << 16)) return Fail();
    if (type != CV_8UC1 && type != CV_32FC1) return Fail();
    const uint64_t elem = type == CV_8UC1 ? 1 : 4;
    if (bytes != static_cast<uint64_t>(rows) * cols * elem || bytes > in_.size()) return Fail();
    cv::Mat out(rows, cols, type);
    std::memcpy(out.data, in_.data(), bytes);
    in_.remove_prefix(bytes);
    *m = out;
    return true;
  }
  bool ok() const { return ok_; }
  bool AtEnd() const { return ok_ && in_.empty(); }

 private:
  bool Fail() {
    ok_ = false;
    return false;
  }
  absl::string_view in_;
  bool ok_ = true;
};

}  // namespace vo::internal

#endif  // VO_CORE_SRC_BYTE_IO_H_
