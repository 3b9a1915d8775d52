#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <cerrno>
#include <chrono>
#include <iostream>
#include <cstring>
#include <stdexcept>
#include <thread>
#include <vector>

#include "core/error.h"
#include "core/file_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

int FilesIn(const fs::path& dir) {
  int n = 0;
  for (const auto& entry : fs::directory_iterator(dir)) n += entry.is_regular_file() ? 1 : 0;
  return n;
}

// `path` holds `content` and is the only file in its folder (no temporary file left beside it).
void ExpectOnlyFile(const fs::path& path, const std::string& content) {
  EXPECT_EQ(ReadTextFile(path), content) << path;
  EXPECT_EQ(FilesIn(path.parent_path()), 1) << path;
}

void ExpectContains(const std::string& text, const std::string& part) {
  EXPECT_NE(text.find(part), std::string::npos) << "'" << part << "' not in: " << text;
}

TEST(AtomicFile, ReplacesWholeFileAndLeavesNoTemp) {
  testing::TempDir dir;
  const auto path = dir / "sub" / "f.txt";
  AtomicWriteFile(path, "first");
  AtomicWriteFile(path, [](std::ostream& out) { out << "second " << 2; });
  ExpectOnlyFile(path, "second 2");
  // A block larger than the stream's buffer, written in one call and byte by byte, arrives whole.
  std::string big(300000, '\0');
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>(i * 7 + i / 1000);
  AtomicWriteFile(path, big);
  EXPECT_EQ(ReadTextFile(path), big);
  AtomicWriteFile(path, [&](std::ostream& out) {
    for (char c : big) out.put(c);
  });
  EXPECT_EQ(ReadTextFile(path), big);
  AtomicWriteFile(path, "");
  ExpectOnlyFile(path, "");
}

TEST(AtomicFile, AFailedWriteKeepsThePreviousFileAndNamesThePathAndTheReason) {
  testing::TempDir dir;
  const auto path = dir / "metrics.json";
  AtomicWriteFile(path, "old");
  for (int64_t after : {0, 5, 70000, 250000}) {
    ScopedWriteFault fault(after);
    const std::string msg = testing::ErrorMessageOf([&] {
      AtomicWriteFile(path, [](std::ostream& out) {
        for (int i = 0; i < 30000; ++i) out << "0123456789";
      });
    });
    ExpectContains(msg, path.string());
    ExpectContains(msg, std::strerror(ENOSPC));
    ExpectContains(msg, "previous file is unchanged");
    EXPECT_EQ(ReadTextFile(path), "old") << "fault after " << after << " bytes";
    EXPECT_EQ(FilesIn(dir.path()), 1) << "temporary file left after a fault at " << after << " bytes";
  }
  {
    ScopedWriteFault fault(2, EIO);
    const std::string msg = testing::ErrorMessageOf([&] { AtomicWriteFile(dir / "new.csv", "a,b\n1,2\n"); });
    ExpectContains(msg, (dir / "new.csv").string());
    ExpectContains(msg, std::strerror(EIO));
    ExpectContains(msg, "no file was written");
    EXPECT_FALSE(fs::exists(dir / "new.csv"));
  }
  // Once the fault is gone, writes work again.
  AtomicWriteFile(path, "new");
  EXPECT_EQ(ReadTextFile(path), "new");
}

TEST(AtomicFile, UnwritablePlacesAreErrorsNamingThePath) {
  testing::TempDir dir;
  testing::WriteFile(dir / "plain", "a regular file");
  // The parent is a regular file.
  const auto under_file = dir / "plain" / "summary.json";
  std::string msg = testing::ErrorMessageOf([&] { AtomicWriteFile(under_file, "{}"); });
  ExpectContains(msg, under_file.string());
  EXPECT_EQ(ReadTextFile(dir / "plain"), "a regular file");
  // The target is a folder (with a file in it): the folder is left alone.
  testing::WriteFile(dir / "taken" / "inside.txt", "x");
  msg = testing::ErrorMessageOf([&] { AtomicWriteFile(dir / "taken", "{}"); });
  ExpectContains(msg, (dir / "taken").string());
  ExpectContains(msg, "cannot write");
  EXPECT_TRUE(fs::is_directory(dir / "taken"));
  EXPECT_EQ(ReadTextFile(dir / "taken" / "inside.txt"), "x");
  EXPECT_EQ(FilesIn(dir.path()), 1);  // only "plain"
}

TEST(AtomicFile, AnExceptionFromTheWriterLeavesTheTargetAlone) {
  testing::TempDir dir;
  const auto path = dir / "model.pt";
  AtomicWriteFile(path, "previous");
  std::string msg = testing::ErrorMessageOf([&] {
    AtomicWriteFile(path, [](std::ostream& out) {
      out << "half of it";
      throw std::runtime_error("serializer exploded\nbacktrace line");
    });
  });
  ExpectContains(msg, path.string());
  ExpectContains(msg, "serializer exploded");
  EXPECT_EQ(msg.find("backtrace line"), std::string::npos) << msg;
  // The project's own errors pass through as they are.
  msg = testing::ErrorMessageOf([&] {
    AtomicWriteFile(path, [](std::ostream& out) {
      out << "x";
      Fail("own message");
    });
  });
  EXPECT_EQ(msg, "own message");
  ExpectOnlyFile(path, "previous");
}

TEST(AtomicFile, PendingFileCommitsOrLeavesNothing) {
  testing::TempDir dir;
  const auto path = dir / "video.mp4";
  AtomicWriteFile(path, "old video");
  {
    PendingFile pending(path);
    EXPECT_EQ(pending.temp_path().parent_path(), path.parent_path());
    EXPECT_EQ(pending.temp_path().extension(), ".mp4");
    testing::WriteFile(pending.temp_path(), "half a video");
  }  // no Commit: an error on the way
  ExpectOnlyFile(path, "old video");
  {
    PendingFile pending(path);
    testing::WriteFile(pending.temp_path(), "new video");
    pending.Commit();
  }
  EXPECT_EQ(ReadTextFile(path), "new video");
  PendingFile nothing(dir / "mesh.ply");
  ExpectContains(testing::ErrorMessageOf([&] { nothing.Commit(); }), (dir / "mesh.ply").string());
  EXPECT_EQ(FilesIn(dir.path()), 1);
}

// Durable writes (checkpoints, the training log) give the same bytes and leave no temporary file; their cost
// against rename-only is printed for a checkpoint-sized file (the README's figure). A line appended durably is
// whole, in order, and a missing folder is an error naming the file.
TEST(AtomicFile, DurableWritesAndAppendsGiveTheSameBytesAndTheirCostIsPrinted) {
  testing::TempDir dir;
  const std::string payload(24 << 20, 'w');  // about a checkpoint of the walk's recipe
  double ms[2] = {0, 0};
  AtomicWriteFile(dir / "warm_up.pt", payload);  // the first write pays for the page cache's growth
  fs::remove(dir / "warm_up.pt");
  for (int round = 0; round < 3; ++round)  // interleaved, so that neither mode gets the quieter moments
    for (const Durability d : {Durability::kRenameOnly, Durability::kFsync}) {
      const fs::path path = dir / (d == Durability::kFsync ? "durable.pt" : "plain.pt");
      const auto start = std::chrono::steady_clock::now();
      AtomicWriteFile(path, payload + std::to_string(round), d);
      ms[d == Durability::kFsync] += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count() / 3;
      EXPECT_EQ(ReadTextFile(path), payload + std::to_string(round));
    }
  AtomicCopyFile(dir / "durable.pt", dir / "copy.pt", Durability::kFsync);
  EXPECT_EQ(ReadTextFile(dir / "copy.pt"), payload + "2");
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
    ++files;
  }
  EXPECT_EQ(files, 3);
  std::cout << "24 MiB file: rename-only " << ms[0] << " ms, fsync of file and folder " << ms[1] << " ms\n";

  const fs::path log = dir / "log.jsonl";
  for (int i = 0; i < 3; ++i) AppendLineDurably(log, "{\"step\": " + std::to_string(i) + "}");
  EXPECT_EQ(ReadTextFile(log), "{\"step\": 0}\n{\"step\": 1}\n{\"step\": 2}\n");
  const std::string missing = (dir / "no_such_folder" / "log.jsonl").string();
  try {
    AppendLineDurably(missing, "x");
    ADD_FAILURE() << "appending under a missing folder succeeded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
}

TEST(AtomicFile, CopyIsExactAndNamesAMissingSource) {
  testing::TempDir dir;
  std::string bytes(200000, 'a');
  for (size_t i = 0; i < bytes.size(); i += 3) bytes[i] = static_cast<char>(i);
  AtomicWriteFile(dir / "last.pt", bytes);
  AtomicCopyFile(dir / "last.pt", dir / "step_4.pt");
  EXPECT_EQ(ReadTextFile(dir / "step_4.pt"), bytes);
  AtomicWriteFile(dir / "empty", "");
  AtomicCopyFile(dir / "empty", dir / "empty_copy");
  EXPECT_EQ(ReadTextFile(dir / "empty_copy"), "");
  ExpectContains(testing::ErrorMessageOf([&] { AtomicCopyFile(dir / "none.pt", dir / "x.pt"); }), "none.pt");
  EXPECT_FALSE(fs::exists(dir / "x.pt"));
}

TEST(AtomicFile, ConcurrentWritersOfOneFileNeverMix) {
  testing::TempDir dir;
  const auto path = dir / "shared.txt";
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      const std::string text(100000, static_cast<char>('a' + t));
      for (int i = 0; i < 10; ++i) AtomicWriteFile(path, text);
    });
  }
  for (auto& th : threads) th.join();
  const std::string final_text = ReadTextFile(path);
  ASSERT_EQ(final_text.size(), 100000u);
  EXPECT_EQ(final_text, std::string(100000, final_text[0]));
  EXPECT_EQ(FilesIn(dir.path()), 1);
}

}  // namespace
}  // namespace rayfusion
