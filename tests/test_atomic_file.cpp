// AtomicFile: whole file or nothing for regular targets; devices and pipes
// are written in place, never replaced by a regular file.
#include <sys/stat.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <future>
#include <sstream>
#include <string>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"

namespace fs = std::filesystem;

namespace {
std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("ccvpe-atomic-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}
}  // namespace

TEST_CASE("atomic file: a regular target gets all of the text or keeps its old content") {
  const fs::path d = fresh_dir("regular");
  const fs::path target = d / "out.json";
  {
    std::ofstream(target) << "old";
  }
  {
    ccvpe::AtomicFile f(target.string());
    f.write(std::string("new text"));
    CHECK(slurp(target) == "old");  // not visible before commit
  }  // no commit: the temporary is removed, the target untouched
  CHECK(slurp(target) == "old");
  CHECK(std::distance(fs::directory_iterator(d), fs::directory_iterator()) == 1);
  {
    ccvpe::AtomicFile f(target.string());
    f.write(std::string("new text"));
    f.commit();
  }
  CHECK(slurp(target) == "new text");
  CHECK(std::distance(fs::directory_iterator(d), fs::directory_iterator()) == 1);
  fs::remove_all(d);
}

TEST_CASE("atomic file: a named pipe is written in place and stays a pipe") {
  const fs::path d = fresh_dir("fifo");
  const fs::path pipe = d / "pipe";
  REQUIRE(::mkfifo(pipe.c_str(), 0600) == 0);
  auto reader = std::async(std::launch::async, [&] { return slurp(pipe); });
  {
    ccvpe::AtomicFile f(pipe.string());
    f.write(std::string("through the pipe"));
    f.commit();
  }
  CHECK(reader.get() == "through the pipe");
  CHECK(fs::is_fifo(pipe));
  CHECK(std::distance(fs::directory_iterator(d), fs::directory_iterator()) == 1);  // no temporary left
  fs::remove_all(d);
}

TEST_CASE("atomic file: /dev/null stays a character device") {
  {
    ccvpe::AtomicFile f("/dev/null");
    f.write(std::string("discarded"));
    f.commit();
  }
  struct stat st {};
  REQUIRE(::stat("/dev/null", &st) == 0);
  CHECK(S_ISCHR(st.st_mode));
}

TEST_CASE("atomic file: a directory target is an error naming it") {
  const fs::path d = fresh_dir("dir");
  CHECK_THROWS_WITH(ccvpe::AtomicFile(d.string()), Catch::Contains(d.string()) && Catch::Contains("directory"));
  fs::remove_all(d);
}
