// A strict reader for the CSV lists the CLI takes (eval pairs, track frames):
// RFC 4180 fields (commas, double quotes, "" inside quotes), LF or CRLF line
// ends, a header row naming the columns, every row with the header's number
// of fields. Blank lines and lines starting with '#' are skipped. Errors are
// ccvpe::Errors of the form "PATH:LINE: ...", naming the column at fault.
#pragma once

#include <cstddef>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

namespace ccvpe {

// Files larger than this are refused before they are read.
constexpr std::size_t kMaxCsvBytes = std::size_t{1} << 30;

class CsvTable {
 public:
  const std::string& path() const { return path_; }
  const std::vector<std::string>& header() const { return header_; }
  std::size_t rows() const { return rows_.size(); }
  // 1-based line of the file where row r starts.
  int line(std::size_t r) const { return lines_.at(r); }
  std::string location(std::size_t r) const;  // "PATH:LINE"

  bool has_column(const std::string& name) const { return column(name) >= 0; }
  int column(const std::string& name) const;  // -1 when absent

  // The cell of row r in column `name`; a missing column is an Error.
  const std::string& text(std::size_t r, const std::string& name) const;
  // The cell as a finite number (the whole cell, surrounding spaces allowed);
  // an empty cell, a missing column or anything else is an Error.
  double number(std::size_t r, const std::string& name) const;
  // nullopt when the column is absent or the cell is empty; else number().
  std::optional<double> optional_number(std::size_t r, const std::string& name) const;
  // "" when the column is absent.
  std::string optional_text(std::size_t r, const std::string& name) const;

  // Throws when any of these columns is missing, naming the first.
  void require_columns(const std::vector<std::string>& names) const;

 private:
  friend CsvTable parse_csv(const std::string& text, const std::string& path);
  friend class CsvReader;
  std::string path_;
  std::vector<std::string> header_;
  std::vector<std::vector<std::string>> rows_;
  std::vector<int> lines_;
};

// `path` is only used in messages. Header names are trimmed of spaces and
// must be non-empty and distinct.
CsvTable parse_csv(const std::string& text, const std::string& path);
CsvTable read_csv(const std::string& path);

// The same file read a row at a time, in memory bounded by the longest row
// (lists too long to hold: a day's frames, a data set's pairs). After a
// next() that returned true, row() is a table of that one row (row 0), with
// the header's columns and the row's line; the same rules and messages as
// read_csv, without its size limit.
class CsvReader {
 public:
  explicit CsvReader(const std::string& path);  // opens the file and reads the header
  bool next();                                  // false at the end
  const CsvTable& row() const { return row_; }
  std::size_t rows() const { return rows_; }    // rows read so far

 private:
  std::ifstream in_;
  CsvTable row_;
  int line_ = 1;
  std::size_t rows_ = 0;
};

}  // namespace ccvpe
