// The one way RayFusion writes a file: into a temporary file in the target's folder, checked (every byte
// written, the stream flushed and closed without error), then renamed over the target. A killed process or a
// failed write (disk full, read-only folder) therefore never leaves a partial file under the final name: the
// target is either the previous file, untouched, or the complete new one. Every failure is a rayfusion::Error
// naming the target path and the reason (the errno text). This guards against killed runs and failed writes;
// With Durability::kFsync (checkpoints, the training log) the file's bytes and then its folder's entry are
// also flushed to the disk before the write returns, so that a finished write survives a power loss too.
//
//   AtomicWriteFile(path, text);                                         // bytes in memory
//   AtomicWriteFile(path, [&](std::ostream& out) { archive.save_to(out); });  // streamed by a serializer
//   PendingFile f(path); cv::VideoWriter w(f.temp_path(), ...); ...; f.Commit();  // writers that need a file name
#pragma once

#include <cerrno>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <ostream>
#include <string>

#include "core/non_copyable.h"

namespace rayfusion {

// kRenameOnly: a killed process never leaves a partial file (enough for outputs that can be made again);
// kFsync: the finished write is on the disk when the call returns (fsync of the file, then of its folder).
enum class Durability { kRenameOnly, kFsync };

// Writes `content` to `path` atomically (see above). Creates the parent folders.
void AtomicWriteFile(const std::filesystem::path& path, const std::string& content,
                     Durability durability = Durability::kRenameOnly);

// Streams the file's content with `write(out)` into the temporary file, then commits it. A failed write
// (the stream's errno), or an exception from `write`, removes the temporary file and leaves `path` as it
// was; a rayfusion::Error thrown by `write` passes through unchanged, any other error is reported naming `path`.
void AtomicWriteFile(const std::filesystem::path& path, const std::function<void(std::ostream& out)>& write,
                     Durability durability = Durability::kRenameOnly);

// Copies `from` to `to` through AtomicWriteFile (a snapshot of a checkpoint, say).
void AtomicCopyFile(const std::filesystem::path& from, const std::filesystem::path& to,
                    Durability durability = Durability::kRenameOnly);

// Appends `line` and a newline to `path` (created when missing) and flushes both to the disk (fsync of the
// file, and of its folder when the file was created): a JSONL log whose finished lines survive a crash or a
// power loss; a process killed mid-call leaves at most this line cut. Throws naming the file.
void AppendLineDurably(const std::filesystem::path& path, const std::string& line);

// fsync of a folder, so that a rename or a new file in it is on the disk. Throws naming the folder.
void SyncFolder(const std::filesystem::path& folder);

// For libraries that write to a file name of their own (cv::VideoWriter, Open3D): write to temp_path() (a
// hidden file in the target's folder with the target's extension, so such libraries pick the same format),
// then Commit(). Destroyed without a Commit (an error on the way), the temporary file is removed and the
// target is left as it was.
class PendingFile : NonCopyable {
 public:
  explicit PendingFile(std::filesystem::path target);
  ~PendingFile();

  const std::filesystem::path& target() const { return target_; }
  const std::filesystem::path& temp_path() const { return temp_; }
  // Renames the temporary file over the target; throws naming the target when the writer produced no file or
  // the rename fails (the temporary file is removed then).
  void Commit();
  // Removes the temporary file now (also what the destructor does when Commit was not called).
  void Discard() noexcept;
  // Throws rayfusion::Error "<target>: cannot write: <reason> (<what was kept>)" and removes the temporary file.
  [[noreturn]] void FailWith(const std::string& reason);

 private:
  std::filesystem::path target_;
  std::filesystem::path temp_;
  bool done_ = false;
};

// Test hook at the file layer: while one is alive, every file written by AtomicWriteFile fails with
// `error_number` (default ENOSPC, "No space left on device") once `bytes` bytes of it have been written.
class ScopedWriteFault : NonCopyable {
 public:
  explicit ScopedWriteFault(int64_t bytes, int error_number = ENOSPC);
  ~ScopedWriteFault();
};

}  // namespace rayfusion
