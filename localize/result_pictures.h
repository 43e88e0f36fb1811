// Pictures of a localization result, for people (not used by the pipeline).
#pragma once

#include <opencv2/core.hpp>

#include "localize/localizer.h"

namespace camreloc {

// The rendered view (8-bit gray) above the query (gray or BGR), each final-round match a line
// between its two pixels: green for inliers, red for outliers.
cv::Mat DrawMatchPairs(const cv::Mat& render8, const cv::Mat& query, const LocalizationResult& r);

// The matches as arrows on the gray query, from the rendered pixel to the matched query pixel.
cv::Mat DrawMatchDisplacements(const cv::Mat& gray, const LocalizationResult& r);

}  // namespace camreloc
