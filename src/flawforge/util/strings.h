// Small string helpers.
#pragma once

#include <algorithm>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

namespace flawforge {

// Levenshtein edit distance.
int EditDistance(std::string_view a, std::string_view b);
// The candidate nearest to `word` by edit distance, or empty if none is close
// (distance > max(2, |word| / 2)).
std::string NearestWord(std::string_view word, const std::vector<std::string>& candidates);
// "a, b or c".
std::string JoinOr(const std::vector<std::string>& words);

// printf-style formatting into a std::string of the length it needs.
template <typename... Args>
std::string Fmt(const char* format, Args... args) {
  const int n = std::snprintf(nullptr, 0, format, args...);
  std::string out(static_cast<size_t>(std::max(n, 0)) + 1, '\0');
  std::snprintf(out.data(), out.size(), format, args...);
  out.pop_back();
  return out;
}

}  // namespace flawforge
