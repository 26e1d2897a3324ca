#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <fstream>

#include "ccvpe/csv.hpp"
#include "ccvpe/error.hpp"

using ccvpe::parse_csv;

TEST_CASE("csv: header, quoted fields, CRLF, comments and blank lines") {
  const ccvpe::CsvTable t = parse_csv(
      "# a comment\r\n"
      " ground , u,v\r\n"
      "\r\n"
      "a.png,1.5, -2e3\r\n"
      "\"b, \"\"quoted\"\"\nname.png\",  7 ,\n",
      "pairs.csv");
  REQUIRE(t.header() == std::vector<std::string>{"ground", "u", "v"});
  REQUIRE(t.rows() == 2);
  CHECK(t.text(0, "ground") == "a.png");
  CHECK(t.number(0, "u") == 1.5);
  CHECK(t.number(0, "v") == -2000.0);
  CHECK(t.line(0) == 4);
  CHECK(t.text(1, "ground") == "b, \"quoted\"\nname.png");
  CHECK(t.line(1) == 5);
  CHECK(t.number(1, "u") == 7.0);
  CHECK_FALSE(t.optional_number(1, "v").has_value());
  CHECK_FALSE(t.optional_number(0, "heading").has_value());
  CHECK(t.optional_text(0, "heading").empty());
  CHECK(t.location(1) == "pairs.csv:5");
}

TEST_CASE("csv: errors name the file, the line and the column") {
  auto message = [](const std::string& text) {
    try {
      parse_csv(text, "f.csv");
    } catch (const ccvpe::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK(message("") == "f.csv: no header row");
  CHECK(message("a,b\n1\n") == "f.csv:2: 1 fields, the header has 2");
  CHECK(message("a,a\n") == "f.csv:1: column 'a' appears twice");
  CHECK(message("a,,b\n") == "f.csv:1: an empty column name in the header");
  CHECK(message("a\n\"open\n") == "f.csv:2: a quoted field is not closed");
  CHECK(message("a\nx\"y\n") == "f.csv:2: a quote inside an unquoted field");
  CHECK(message("a\n\"x\"y\n") == "f.csv:2: text after a closing quote");

  const ccvpe::CsvTable t = parse_csv("a,b\n1x,nan\n,1e999\n", "f.csv");
  auto number_error = [&](std::size_t r, const std::string& c) {
    try {
      t.number(r, c);
    } catch (const ccvpe::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK(number_error(0, "a") == "f.csv:2: column 'a': '1x' is not a finite number");
  CHECK(number_error(0, "b") == "f.csv:2: column 'b': 'nan' is not a finite number");
  CHECK(number_error(1, "a") == "f.csv:3: column 'a' is empty");
  CHECK(number_error(1, "b") == "f.csv:3: column 'b': '1e999' is not a finite number");
  CHECK(number_error(0, "c") == "f.csv: no column 'c' in the header");
  CHECK_THROWS_WITH(t.require_columns({"a", "zz"}), "f.csv: no column 'zz' in the header");
  CHECK_THROWS_WITH(ccvpe::read_csv("/nonexistent/x.csv"), "/nonexistent/x.csv: cannot open: no such file");
}

TEST_CASE("csv: CsvReader reads a file row by row as read_csv does, errors included") {
  const std::string path = std::string("/tmp/ccvpe-csv-") + std::to_string(::getpid()) + ".csv";
  const std::vector<std::string> texts = {
      "# a comment\r\n ground , u,v\r\n\r\na.png,1.5, -2e3\r\n\"b, \"\"quoted\"\"\nname.png\",  7 ,\n",
      "a,b\n1,2\n#x\n\n3,4",  // no newline at the end
      "a\n\r\n\rx\n",        // a lone CR starts a field
      "", "a,b\n1\n", "a,a\n", "a,,b\n", "a\n\"open\n", "a\nx\"y\n", "a\n\"x\"y\n", std::string("a\nok\nx\0y\n", 10)};
  auto outcome = [](auto&& read) {
    try {
      return read();
    } catch (const ccvpe::Error& e) {
      return std::string("error: ") + e.what();
    }
  };
  for (const std::string& text : texts) {
    INFO(text);
    {
      std::ofstream f(path, std::ios::binary);
      f << text;
    }
    // Every row as "LINE:field|field" after the header, or the error.
    const std::string want = outcome([&] {
      const ccvpe::CsvTable t = parse_csv(text, path);
      std::string s;
      for (const std::string& h : t.header()) s += h + "|";
      for (std::size_t r = 0; r < t.rows(); ++r) {
        s += "\n" + std::to_string(t.line(r)) + ":";
        for (const std::string& h : t.header()) s += t.text(r, h) + "|";
      }
      return s;
    });
    const std::string got = outcome([&] {
      ccvpe::CsvReader reader(path);
      std::string s;
      for (const std::string& h : reader.row().header()) s += h + "|";
      while (reader.next()) {
        const ccvpe::CsvTable& t = reader.row();
        s += "\n" + std::to_string(t.line(0)) + ":";
        for (const std::string& h : t.header()) s += t.text(0, h) + "|";
      }
      return s;
    });
    CHECK(got == want);
  }
  std::remove(path.c_str());
  CHECK_THROWS_WITH(ccvpe::CsvReader("/nonexistent/x.csv"), "/nonexistent/x.csv: cannot open: no such file");
}
