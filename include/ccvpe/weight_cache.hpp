// The packed-weights cache: a model's weights as its layers hold them after
// Model::load (repacked into the kernels' panels, BatchNorm folded), one file
// per model file and kernel level. Loading from it maps the file read-only
// (the weights are used in place from the page cache) instead of checking the
// model file's 220 MB and repacking them into fresh memory: about 0.05 s
// instead of 0.6 s. Model::load(path, LoadOptions) uses it.
//
// A cache file is used only when everything it was made from is unchanged:
// the model file's size, modification time and stored header and data
// CRC-32s, the kernel level (isa.hpp), the library version and the layout of
// this file; and only when its own checksum over all its bytes (a 64-bit
// sum of 32-bit words, checked in parallel) matches. Anything else (stale,
// truncated, corrupt, another version) is rejected with the reason in
// LoadInfo::rejected, the model file is loaded in full and the cache file
// rewritten. It is written to a temporary file and renamed into place, so a
// reader sees a whole file or none, and two processes that write at once
// leave one whole file; a process holding the old one keeps its mapping.
// A directory keeps the 8 most recently used cache files (about 230 MB each);
// writing a ninth removes the oldest.
// The format is this library's own and not for exchange (weights_format.md
// is the exchange format).
#pragma once

#include <string>

namespace ccvpe {

// The cache directory the command-line tools use: $CCVPE_WEIGHT_CACHE when
// set ("" or "off" turn the cache off: returns ""), else
// $XDG_CACHE_HOME/ccvpe, else $HOME/.cache/ccvpe, else "".
std::string default_weight_cache_dir();

// The cache file of a model file in `dir`:
// DIR/STEM-HASH-ISA.packed, HASH from the model file's absolute path, ISA the
// kernel level in use (a file per model path and level; a changed model file
// replaces its cache file).
std::string weight_cache_path(const std::string& dir, const std::string& model_path);

}  // namespace ccvpe
