#include "ccvpe/csv.hpp"

#include <cerrno>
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

CsvTable parse_csv(const std::string& text, const std::string& path) {
  CsvTable t;
  t.path_ = path;
  std::size_t i = 0;
  const std::size_t n = text.size();
  int line = 1;
  bool have_header = false;
  while (i < n) {
    const int start_line = line;
    // Skip blank and comment lines (outside quotes, at a record's start).
    if (text[i] == '\n' || (text[i] == '\r' && i + 1 < n && text[i + 1] == '\n') || text[i] == '#') {
      while (i < n && text[i] != '\n') ++i;
      ++i;
      ++line;
      continue;
    }
    std::vector<std::string> fields(1);
    bool quoted = false;  // inside a quoted field
    bool was_quoted = false;
    for (;;) {
      if (i >= n) {
        if (quoted) throw Error(path + ":" + std::to_string(start_line) + ": a quoted field is not closed");
        break;
      }
      const char ch = text[i];
      if (ch == '\0') throw Error(path + ":" + std::to_string(line) + ": NUL byte");
      if (quoted) {
        if (ch == '"') {
          if (i + 1 < n && text[i + 1] == '"') {
            fields.back() += '"';
            i += 2;
          } else {
            quoted = false;
            ++i;
          }
          continue;
        }
        if (ch == '\n') ++line;
        fields.back() += ch;
        ++i;
        continue;
      }
      if (ch == '"') {
        if (!trimmed(fields.back()).empty() || was_quoted)
          throw Error(path + ":" + std::to_string(line) + ": a quote inside an unquoted field");
        fields.back().clear();
        quoted = was_quoted = true;
        ++i;
        continue;
      }
      if (ch == ',') {
        fields.emplace_back();
        was_quoted = false;
        ++i;
        continue;
      }
      if (ch == '\r' && i + 1 < n && text[i + 1] == '\n') ++i;
      if (text[i] == '\n') {
        ++i;
        ++line;
        break;
      }
      if (was_quoted && ch != ' ' && ch != '\t')
        throw Error(path + ":" + std::to_string(line) + ": text after a closing quote");
      if (!was_quoted) fields.back() += ch;
      ++i;
    }
    if (!have_header) {
      for (std::string& f : fields) {
        f = trimmed(f);
        if (f.empty()) throw Error(path + ":" + std::to_string(start_line) + ": an empty column name in the header");
        for (const std::string& g : t.header_)
          if (g == f) throw Error(path + ":" + std::to_string(start_line) + ": column '" + f + "' appears twice");
        t.header_.push_back(f);
      }
      have_header = true;
      continue;
    }
    if (fields.size() != t.header_.size())
      throw Error(path + ":" + std::to_string(start_line) + ": " + std::to_string(fields.size()) +
                  " fields, the header has " + std::to_string(t.header_.size()));
    t.rows_.push_back(std::move(fields));
    t.lines_.push_back(start_line);
  }
  if (!have_header) throw Error(path + ": no header row");
  return t;
}

CsvTable read_csv(const std::string& path) { return parse_csv(read_file(path, kMaxCsvBytes), path); }

}  // namespace ccvpe
