// Which aligner a chain stage runs with (pipeline::resolve_alignment): "onboard", the default of
// track, eval and mine, never takes the generator's truth.
#include "pipeline/alignment.hpp"

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::pipeline {
namespace {

DetectAlignConfig trained(const std::string& mode, const std::string& checkpoint = "") {
  DetectAlignConfig c;
  c.mode = mode;
  c.checkpoint = checkpoint;
  return c;
}

TEST(Alignment, OnboardIsTheRunsFlowNetElseLkNeverTruth) {
  EXPECT_EQ(resolve_alignment(trained("truth"), "onboard", std::nullopt).mode, "lk");
  EXPECT_EQ(resolve_alignment(trained("none"), "onboard", std::nullopt).mode, "lk");
  EXPECT_EQ(resolve_alignment(trained("lk"), "onboard", std::nullopt).mode, "lk");
  const DetectAlignConfig f =
      resolve_alignment(trained("flownet", "a.pt"), "onboard", std::nullopt);
  EXPECT_EQ(f.mode, "flownet");
  EXPECT_EQ(f.checkpoint, "a.pt");
  // --aligner wins over both.
  const DetectAlignConfig g = resolve_alignment(trained("truth"), "onboard", "b.pt");
  EXPECT_EQ(g.mode, "flownet");
  EXPECT_EQ(g.checkpoint, "b.pt");
}

TEST(Alignment, DetectorKeepsTheTrainingModeAndAModeIsTaken) {
  EXPECT_EQ(resolve_alignment(trained("truth"), "detector", std::nullopt).mode, "truth");
  EXPECT_EQ(resolve_alignment(trained("flownet", "a.pt"), "lk", std::nullopt).mode, "lk");
  EXPECT_EQ(resolve_alignment(trained("lk"), "none", std::nullopt).mode, "none");
  EXPECT_THROW(resolve_alignment(trained("truth"), "flownet", std::nullopt), Error);
}

}  // namespace
}  // namespace airtrack::pipeline
