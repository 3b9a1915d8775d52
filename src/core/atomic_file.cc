#include "core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <fstream>
#include <system_error>
#include <vector>

#include "core/error.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

std::atomic<int64_t> g_fault_after_bytes{-1};  // < 0: no fault injected
std::atomic<int> g_fault_errno{0};

std::string ErrnoText(int error_number) { return std::strerror(error_number); }

// The first line of an exception message (LibTorch's carry a backtrace after it), at most 300 characters.
std::string FirstLine(const std::string& what) {
  std::string line = what.substr(0, what.find('\n'));
  if (line.size() > 300) line = line.substr(0, 300) + "...";
  return line;
}

// ::write(2) of all `size` bytes, again after EINTR and short writes: 0, or the errno that stopped it;
// *written says how many bytes went out either way.
int WriteFully(int fd, const char* data, size_t size, size_t* written) {
  *written = 0;
  while (*written < size) {
    const ssize_t n = ::write(fd, data + *written, size - *written);
    if (n < 0) {
      if (errno != EINTR) return errno;
      continue;
    }
    *written += static_cast<size_t>(n);
  }
  return 0;
}

// An output stream buffer over a POSIX file descriptor that remembers the errno of the first failed write,
// so that the error can say why (std::ofstream only says that it failed). After a failure it drops the rest
// of the bytes but keeps reporting success to the writer: serializers that see a failing stream may throw
// from a destructor (LibTorch's zip writer does: std::terminate), so the failure is reported once the writer
// has returned, by AtomicWriteFile, and the temporary file is never committed.
class FdOutBuf : public std::streambuf {
 public:
  explicit FdOutBuf(int fd) : fd_(fd), buffer_(1 << 16) { setp(buffer_.data(), buffer_.data() + buffer_.size()); }
  ~FdOutBuf() override { Close(); }

  int error() const { return error_; }

  // Writes what is buffered and flushes the file to the disk; returns the errno of a failed fsync (0 = fine).
  int SyncToDisk() {
    if (fd_ < 0) return EBADF;
    Drain();
    return ::fsync(fd_) == 0 ? 0 : errno;
  }

  // Writes what is buffered and closes the descriptor; returns the errno of a failed close (0 = fine).
  int Close() {
    if (fd_ < 0) return 0;
    Drain();
    const int rc = ::close(fd_);
    fd_ = -1;
    return rc == 0 ? 0 : errno;
  }

 protected:
  int_type overflow(int_type ch) override {
    Drain();
    if (!traits_type::eq_int_type(ch, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(ch);
      pbump(1);
    }
    return traits_type::not_eof(ch);
  }

  std::streamsize xsputn(const char* s, std::streamsize n) override {
    if (n < static_cast<std::streamsize>(buffer_.size())) return std::streambuf::xsputn(s, n);
    // Large blocks (tensor data) go straight to the file.
    Drain();
    WriteAll(s, static_cast<size_t>(n));
    return n;
  }

  int sync() override {
    Drain();
    return 0;
  }

 private:
  void Drain() {
    const size_t pending = static_cast<size_t>(pptr() - pbase());
    setp(buffer_.data(), buffer_.data() + buffer_.size());
    WriteAll(buffer_.data(), pending);
  }

  void WriteAll(const char* data, size_t size) {
    if (fd_ < 0 && error_ == 0) error_ = EBADF;
    while (size > 0 && error_ == 0) {
      size_t chunk = size;
      const int64_t limit = g_fault_after_bytes.load();
      if (limit >= 0) {
        if (written_ >= limit) {
          error_ = g_fault_errno.load();
          return;
        }
        chunk = std::min<size_t>(chunk, static_cast<size_t>(limit - written_));
      }
      size_t done = 0;
      error_ = WriteFully(fd_, data, chunk, &done);
      data += done;
      size -= done;
      written_ += static_cast<int64_t>(done);
    }
  }

  int fd_;
  std::vector<char> buffer_;
  int error_ = 0;
  int64_t written_ = 0;
};

}  // namespace

PendingFile::PendingFile(fs::path target) : target_(std::move(target)) {
  RAYFUSION_CHECK(!target_.filename().empty(), target_.string(), ": cannot write: not a file name");
  static std::atomic<int64_t> counter{0};
  const fs::path folder = target_.parent_path();
  temp_ = folder / ("." + target_.stem().string() + ".tmp" + std::to_string(::getpid()) + "_" +
                    std::to_string(counter++) + target_.extension().string());
  if (!folder.empty()) {
    std::error_code ec;
    fs::create_directories(folder, ec);
    if (ec || !fs::is_directory(folder)) {
      done_ = true;  // nothing to remove
      FailWith("cannot create its folder " + folder.string() + ": " + (ec ? ec.message() : "not a directory"));
    }
  }
}

PendingFile::~PendingFile() {
  if (!done_) Discard();
}

void PendingFile::Discard() noexcept {
  std::error_code ec;
  fs::remove(temp_, ec);
  done_ = true;
}

void PendingFile::FailWith(const std::string& reason) {
  if (!done_) Discard();
  std::error_code ec;
  const bool kept = fs::is_regular_file(target_, ec);
  ::rayfusion::Fail(target_.string(), ": cannot write: ", reason,
                    kept ? " (the previous file is unchanged)" : " (no file was written)");
}

void PendingFile::Commit() {
  RAYFUSION_CHECK(!done_, target_.string(), ": cannot write: the file was already committed or discarded");
  std::error_code ec;
  if (!fs::is_regular_file(temp_, ec)) FailWith("the writer produced no file (" + temp_.filename().string() + ")");
  fs::rename(temp_, target_, ec);
  if (ec) FailWith("cannot rename " + temp_.filename().string() + " over it: " + ec.message());
  done_ = true;
}

void AtomicWriteFile(const fs::path& path, const std::function<void(std::ostream& out)>& write, Durability durability) {
  PendingFile file(path);
  const int fd = ::open(file.temp_path().c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) file.FailWith("cannot create a temporary file in its folder: " + ErrnoText(errno));
  FdOutBuf buffer(fd);
  std::ostream out(&buffer);
  std::string writer_error;
  try {
    write(out);
    out.flush();
  } catch (const Error&) {
    if (buffer.error() != 0) file.FailWith(ErrnoText(buffer.error()));
    buffer.Close();
    file.Discard();
    throw;
  } catch (const std::exception& e) {
    writer_error = FirstLine(e.what());
  } catch (...) {
    writer_error = "unknown exception while writing";
  }
  const bool durable = durability == Durability::kFsync;
  const int sync_error = durable && buffer.error() == 0 && writer_error.empty() ? buffer.SyncToDisk() : 0;
  const int close_error = buffer.Close();
  // The errno of a failed write explains the rest (a serializer's own error about it, a failed stream).
  if (buffer.error() != 0) file.FailWith(ErrnoText(buffer.error()));
  if (!writer_error.empty()) file.FailWith(writer_error);
  if (!out.good()) file.FailWith("the output stream failed");
  if (sync_error != 0) file.FailWith("flushing it to the disk (fsync) failed: " + ErrnoText(sync_error));
  if (close_error != 0) file.FailWith("closing the file failed: " + ErrnoText(close_error));
  file.Commit();
  if (durable) SyncFolder(path.has_parent_path() ? path.parent_path() : fs::path("."));
}

void AtomicWriteFile(const fs::path& path, const std::string& content, Durability durability) {
  AtomicWriteFile(
      path, [&](std::ostream& out) { out.write(content.data(), static_cast<std::streamsize>(content.size())); },
      durability);
}

void SyncFolder(const fs::path& folder) {
  const int fd = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  RAYFUSION_CHECK(fd >= 0, folder.string(), ": cannot open the folder to flush it to the disk: ", ErrnoText(errno));
  const int rc = ::fsync(fd);
  const int sync_errno = errno;
  ::close(fd);
  RAYFUSION_CHECK(rc == 0, folder.string(), ": flushing the folder to the disk (fsync) failed: ", ErrnoText(sync_errno));
}

void AppendLineDurably(const fs::path& path, const std::string& line) {
  const bool created = !fs::exists(path);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0666);
  RAYFUSION_CHECK(fd >= 0, "cannot append to ", path.string(), ": ", ErrnoText(errno));
  const std::string text = line + "\n";
  size_t written = 0;
  int error = WriteFully(fd, text.data(), text.size(), &written);
  if (error == 0 && ::fsync(fd) != 0) error = errno;
  ::close(fd);
  RAYFUSION_CHECK(error == 0, "cannot append to ", path.string(), ": ", ErrnoText(error));
  if (created) SyncFolder(path.has_parent_path() ? path.parent_path() : fs::path("."));
}

void AtomicCopyFile(const fs::path& from, const fs::path& to, Durability durability) {
  std::ifstream in(from, std::ios::binary);
  RAYFUSION_CHECK(in.is_open(), from.string(), ": cannot open for reading: ", ErrnoText(errno));
  AtomicWriteFile(to, [&](std::ostream& out) {
    std::vector<char> chunk(1 << 16);
    while (in) {
      in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
      out.write(chunk.data(), in.gcount());
    }
    RAYFUSION_CHECK(!in.bad(), from.string(), ": read error while copying it to ", to.string());
  }, durability);
}

ScopedWriteFault::ScopedWriteFault(int64_t bytes, int error_number) {
  g_fault_errno = error_number;
  g_fault_after_bytes = bytes;
}

ScopedWriteFault::~ScopedWriteFault() { g_fault_after_bytes = -1; }

}  // namespace rayfusion
