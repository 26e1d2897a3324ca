// parse_csv on arbitrary text, then every cell through each accessor.
#include <string>

#include "ccvpe/error.hpp"
#include "ccvpe/csv.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const ccvpe::CsvTable t = ccvpe::parse_csv(text, "fuzz.csv");
    for (std::size_t r = 0; r < t.rows(); ++r) {
      (void)t.location(r);
      for (const std::string& col : t.header()) {
        (void)t.text(r, col);
        (void)t.optional_text(r, col);
        try {
          (void)t.number(r, col);
        } catch (const ccvpe::Error&) {
        }
        try {
          (void)t.optional_number(r, col);
        } catch (const ccvpe::Error&) {
        }
      }
    }
    try {
      t.require_columns({"ground", "aerial"});
    } catch (const ccvpe::Error&) {
    }
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
