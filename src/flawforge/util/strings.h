// Small string helpers.
#pragma once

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

}  // namespace flawforge
