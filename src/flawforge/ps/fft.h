// flawforge's own real transforms for the height integrators: orthonormal
// DCT-II / DCT-III of images whose sides factor into 2, 3 and 5, in float.
//
// A mixed-radix (2, 3, 4, 5) Stockham complex FFT runs eight sequences at once
// (one per SIMD lane, GCC vector extension: an AVX2 clone and a portable
// one); two real sequences share one complex FFT (the "two for one" trick),
// and the DCT of a length-N sequence is an N-point real FFT of its
// even-then-reversed-odd reordering (Makhoul 1980). Columns are transformed in
// strips of 16 read straight from the image, rows in strips of 16 rows through
// 8 x 8 transposes, the strips on OpenCV's threads. Every sequence is
// transformed on its own, so results do not depend on the thread count.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace flawforge::ps::fft {

// Whether n >= 1 factors into 2, 3 and 5 only (the sizes these transforms take).
bool Supported(int n);

// Orthonormal DCT-II (inverse = false) or its inverse, the orthonormal DCT-III
// (inverse = true), of each of the data.size() / n sequences of length n in
// `data` (sequence j at data[j * n ...]), in place. n must be Supported().
void DctSequences(std::vector<float>& data, int n, bool inverse);

// 2-D orthonormal DCT-II (or DCT-III) of a CV_32FC1 image, in place. Both
// sides must be Supported().
void Dct2(cv::Mat& image, bool inverse);

// Solves sum_{neighbours}(z_n - z) = rhs on the grid with reflecting (Neumann)
// boundary and mean 0, in place (CV_32FC1; both sides Supported()): forward
// DCT of the columns, then per strip of rows the forward row DCT, the divide by
// the Laplacian's eigenvalues and the inverse row DCT in one pass, then the
// inverse column DCT.
void SolveNeumannPoisson(cv::Mat& rhs);

// Frankot-Chellappa in the DCT / DST form of ps/integrate.cc from ax(r, c) =
// (-1)^c dz/dcol and ay(r, c) = (-1)^r dz/drow (CV_32FC1, both sides
// Supported()). Returns the height (mean 0) in `ax`; `ay` is overwritten too.
void FrankotChellappa(cv::Mat& ax, cv::Mat& ay);

}  // namespace flawforge::ps::fft
