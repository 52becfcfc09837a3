#pragma once
// Image sequences on disk.

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace fabmap {

// "Natural" order: runs of digits compare as numbers, so 2.jpg < 10.jpg. This is the
// "sorted file order" of every command: image k of a sequence is the k-th file in it.
bool naturalLess(const std::string& a, const std::string& b);

// A ground-truth picture kept beside a sequence's images, by its name: a stem ending in
// "_GT" (RTAB-Map's samples_GT.bmp), "groundtruth", "ground_truth" or "ground-truth", any case.
bool isGroundTruthPicture(const std::filesystem::path& file);

// The image files directly in `dir`, in natural order of their names: those whose extension
// (lower case, without the dot) is in `extensions`, by default jpg, jpeg, png, bmp, pgm,
// ppm, tif, tiff and webp. Ground-truth pictures (isGroundTruthPicture) and files in
// `exclude` are skipped, so every command (train, words, run, eval, explain, stream) reads
// the same images of a folder. Throws Error when `dir` is not a folder or has no image.
std::vector<std::filesystem::path> listImages(
    const std::string& dir, const std::vector<std::string>& extensions = {},
    const std::vector<std::filesystem::path>& exclude = {});

// Loads an image as 8-bit grey. Throws Error naming the file when it cannot be decoded or
// is empty.
cv::Mat loadGreyImage(const std::filesystem::path& path);

}  // namespace fabmap
