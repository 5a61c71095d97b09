// The bundle manifest reader: what export writes reads back, and a broken manifest is a one-line
// input Error naming the field (fuzz/manifest.cpp fuzzes the same reader).
#include "export/manifest.hpp"

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::exporter {
namespace {

const std::string kSha(64, 'a');

Json entry() {
  return {{"name", "primary"},
          {"kind", "detector"},
          {"torchscript", "primary.pt"},
          {"onnx", "primary.onnx"},
          {"inputs", Json::array({{{"name", "x"}, {"shape", {1, 6, 512, 640}}}})},
          {"thresholds", {{"score", 0.5}}},
          {"config", {{"version", 1}}},
          {"files",
           {{"primary.pt", {{"bytes", 10}, {"sha256", kSha}}},
            {"primary.onnx", {{"bytes", 10}, {"sha256", std::string(64, 'b')}}}}}};
}

std::string error_of(const Json& j) {
  try {
    manifest_from_json(j, "m.json");
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 1);
    return e.what();
  }
  return "";
}

TEST(Manifest, WhatExportWritesReadsBack) {
  Json cls = entry();
  cls["name"] = "classifier", cls["kind"] = "classifier", cls["onnx"] = nullptr;
  cls["thresholds"] = {{"operating", 0.25}, {"operating_source", "val"}};
  const Manifest m = manifest_from_json({{"version", 1}, {"models", {entry(), cls}}}, "m.json");
  EXPECT_EQ(m.names(), (std::vector<std::string>{"primary", "classifier"}));
  const ManifestModel& p = *m.find("primary");
  EXPECT_EQ(p.torchscript, "primary.pt");
  EXPECT_EQ(p.sha256, kSha);
  EXPECT_EQ(p.input_shape, (std::vector<std::int64_t>{1, 6, 512, 640}));
  EXPECT_EQ(p.threshold("score"), 0.5);
  EXPECT_EQ(p.config["version"], 1);
  EXPECT_EQ(m.find("classifier")->threshold("operating"), 0.25);
  EXPECT_FALSE(m.find("classifier")->threshold("score"));
  EXPECT_EQ(m.find("flownet"), nullptr);
}

TEST(Manifest, ABrokenFieldIsAnErrorNamingIt) {
  EXPECT_EQ(error_of(Json::array()), "m.json: expected an object, got [] (a list)");
  EXPECT_EQ(error_of({{"models", 3}}), "m.json: models: expected a list, got 3 (an integer)");
  EXPECT_EQ(error_of({{"models", {7}}}),
            "m.json: models/0: expected an object, got 7 (an integer)");
  Json e = entry();
  e["inputs"][0]["shape"] = {1, 3};
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/inputs/0/shape: expected 4 positive integers [N, C, H, W], got "
            "[1,3] (a list)");
  e = entry();
  e["torchscript"] = "../../etc/x.pt";
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/torchscript: expected a file inside the bundle folder, got "
            "\"../../etc/x.pt\"");
  e = entry();
  e["files"]["primary.pt"].erase("sha256");
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/files/primary.pt/sha256: expected 64 hex digits, got nothing");
  e = entry();
  e["thresholds"]["score"] = "high";
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/thresholds/score: expected a number, got \"high\" (a string)");
  e = entry();
  e.erase("config");
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/config: expected an object, got nothing");
  EXPECT_EQ(error_of({{"models", {entry(), entry()}}}),
            "m.json: models/1/name: \"primary\" is already an earlier model's");
  e = entry();
  e["kind"] = "segmenter";
  EXPECT_EQ(error_of({{"models", {e}}}),
            "m.json: models/0/kind: expected one of detector, flownet, classifier, got "
            "\"segmenter\" (a string)");
}

}  // namespace
}  // namespace airtrack::exporter
