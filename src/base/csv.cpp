#include "ccvpe/csv.hpp"

#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "ccvpe/error.hpp"
#include "ccvpe/files.hpp"

namespace ccvpe {
namespace {

std::string trimmed(const std::string& s) {
  const std::size_t b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  const std::size_t e = s.find_last_not_of(" \t");
  return s.substr(b, e - b + 1);
}

}  // namespace

std::string CsvTable::location(std::size_t r) const { return path_ + ":" + std::to_string(line(r)); }

int CsvTable::column(const std::string& name) const {
  for (std::size_t c = 0; c < header_.size(); ++c)
    if (header_[c] == name) return static_cast<int>(c);
  return -1;
}

void CsvTable::require_columns(const std::vector<std::string>& names) const {
  for (const std::string& n : names)
    if (column(n) < 0) throw Error(path_ + ": no column '" + n + "' in the header");
}

const std::string& CsvTable::text(std::size_t r, const std::string& name) const {
  const int c = column(name);
  if (c < 0) throw Error(path_ + ": no column '" + name + "' in the header");
  return rows_.at(r)[c];
}

std::string CsvTable::optional_text(std::size_t r, const std::string& name) const {
  const int c = column(name);
  return c < 0 ? std::string() : rows_.at(r)[c];
}

double CsvTable::number(std::size_t r, const std::string& name) const {
  const std::string cell = trimmed(text(r, name));
  if (cell.empty()) throw Error(location(r) + ": column '" + name + "' is empty");
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(cell.c_str(), &end);
  if (end != cell.c_str() + cell.size() || errno == ERANGE || !std::isfinite(v))
    throw Error(location(r) + ": column '" + name + "': '" + cell + "' is not a finite number");
  return v;
}

std::optional<double> CsvTable::optional_number(std::size_t r, const std::string& name) const {
  const int c = column(name);
  if (c < 0 || trimmed(rows_.at(r)[c]).empty()) return std::nullopt;
  return number(r, name);
}

namespace {

// Characters of a string, or of a file through its buffer: peek() and get()
// give -1 at the end.
struct StringSource {
  const std::string& text;
  std::size_t i = 0;
  int peek() const { return i < text.size() ? static_cast<unsigned char>(text[i]) : -1; }
  int get() { return i < text.size() ? static_cast<unsigned char>(text[i++]) : -1; }
};
struct FileSource {
  std::streambuf* buf;
  int peek() const {
    const auto c = buf->sgetc();
    return c == std::char_traits<char>::eof() ? -1 : c;
  }
  int get() {
    const auto c = buf->sbumpc();
    return c == std::char_traits<char>::eof() ? -1 : c;
  }
};

// One record (RFC 4180, as the header of csv.hpp says) into fields, skipping
// blank and comment lines before it; false at the end. line: the line the
// source is at, advanced; start_line: where the record began.
template <class Source>
bool read_record(Source& src, const std::string& path, int& line, int& start_line, std::vector<std::string>& fields) {
  for (;;) {  // blank and comment lines (outside quotes, at a record's start)
    const int c = src.peek();
    if (c < 0) return false;
    if (c == '#') {
      while (src.peek() >= 0 && src.get() != '\n') {
      }
      ++line;
      continue;
    }
    if (c == '\n') {
      src.get(), ++line;
      continue;
    }
    if (c == '\r') {  // "\r\n" is a blank line; a lone '\r' starts a field
      src.get();
      if (src.peek() == '\n') {
        src.get(), ++line;
        continue;
      }
      fields.assign(1, std::string(1, '\r'));
      break;
    }
    fields.assign(1, std::string());
    break;
  }
  start_line = line;
  bool quoted = false;  // inside a quoted field
  bool was_quoted = false;
  for (;;) {
    const int ch = src.get();
    if (ch < 0) {
      if (quoted) throw Error(path + ":" + std::to_string(start_line) + ": a quoted field is not closed");
      return true;
    }
    if (ch == '\0') throw Error(path + ":" + std::to_string(line) + ": NUL byte");
    if (quoted) {
      if (ch == '"') {
        if (src.peek() == '"') {
          src.get();
          fields.back() += '"';
        } else {
          quoted = false;
        }
        continue;
      }
      if (ch == '\n') ++line;
      fields.back() += static_cast<char>(ch);
      continue;
    }
    if (ch == '"') {
      if (!trimmed(fields.back()).empty() || was_quoted)
        throw Error(path + ":" + std::to_string(line) + ": a quote inside an unquoted field");
      fields.back().clear();
      quoted = was_quoted = true;
      continue;
    }
    if (ch == ',') {
      fields.emplace_back();
      was_quoted = false;
      continue;
    }
    if (ch == '\n' || (ch == '\r' && src.peek() == '\n')) {
      if (ch == '\r') src.get();
      ++line;
      return true;
    }
    if (was_quoted && ch != ' ' && ch != '\t')
      throw Error(path + ":" + std::to_string(line) + ": text after a closing quote");
    if (!was_quoted) fields.back() += static_cast<char>(ch);
  }
}

// The header row: names trimmed, non-empty and distinct.
template <class Source>
std::vector<std::string> read_header(Source& src, const std::string& path, int& line) {
  std::vector<std::string> fields, header;
  int start_line = 0;
  if (!read_record(src, path, line, start_line, fields)) throw Error(path + ": no header row");
  for (std::string& f : fields) {
    f = trimmed(f);
    if (f.empty()) throw Error(path + ":" + std::to_string(start_line) + ": an empty column name in the header");
    for (const std::string& g : header)
      if (g == f) throw Error(path + ":" + std::to_string(start_line) + ": column '" + f + "' appears twice");
    header.push_back(f);
  }
  return header;
}

void check_width(const std::vector<std::string>& fields, const std::vector<std::string>& header,
                 const std::string& path, int start_line) {
  if (fields.size() != header.size())
    throw Error(path + ":" + std::to_string(start_line) + ": " + std::to_string(fields.size()) +
                " fields, the header has " + std::to_string(header.size()));
}

}  // namespace

CsvTable parse_csv(const std::string& text, const std::string& path) {
  CsvTable t;
  t.path_ = path;
  StringSource src{text};
  int line = 1, start_line = 0;
  t.header_ = read_header(src, path, line);
  std::vector<std::string> fields;
  while (read_record(src, path, line, start_line, fields)) {
    check_width(fields, t.header_, path, start_line);
    t.rows_.push_back(std::move(fields));
    t.lines_.push_back(start_line);
  }
  return t;
}

CsvReader::CsvReader(const std::string& path) : in_(path, std::ios::binary) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0)
    throw Error(path + ": cannot open: " + (errno == ENOENT ? "no such file" : std::strerror(errno)));
  if (S_ISDIR(st.st_mode)) throw Error(path + ": is a directory");
  if (!in_) throw Error(path + ": cannot open: " + std::strerror(errno));
  row_.path_ = path;
  FileSource src{in_.rdbuf()};
  row_.header_ = read_header(src, path, line_);
  row_.rows_.resize(1);
  row_.lines_.resize(1);
}

bool CsvReader::next() {
  FileSource src{in_.rdbuf()};
  int start_line = 0;
  if (!read_record(src, row_.path_, line_, start_line, row_.rows_[0])) {
    if (in_.bad()) throw Error(row_.path_ + ": read error");
    return false;
  }
  check_width(row_.rows_[0], row_.header_, row_.path_, start_line);
  row_.lines_[0] = start_line;
  ++rows_;
  return true;
}

CsvTable read_csv(const std::string& path) { return parse_csv(read_file(path, kMaxCsvBytes), path); }

}  // namespace ccvpe
