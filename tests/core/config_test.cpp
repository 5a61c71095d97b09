#include "core/config.hpp"

#include <fstream>

#include <gtest/gtest.h>

#include "core/fs.hpp"

namespace airtrack {
namespace {

struct Camera {
  int width = 640;
  double hfov_deg = 37.0;
  std::string model = "pinhole";
  template <class V>
  void fields(V& v) {
    v("width", width, config::at_least(16));
    v("hfov_deg", hfov_deg, config::in_range(1.0, 179.0));
    v("model", model, config::one_of({"pinhole", "fisheye"}));
  }
};

struct Train {
  int epochs = 3;
  bool resume = false;
  std::vector<double> weights{1.0, 0.1};
  template <class V>
  void fields(V& v) {
    v("epochs", epochs, config::at_least(1));
    v("resume", resume);
    v("weights", weights, config::at_least(0.0));
  }
};

struct Top {
  static constexpr int kVersion = 1;
  int version = kVersion;
  Camera camera;
  Train train;
  template <class V>
  void fields(V& v) {
    v("version", version);
    v("camera", camera);
    v("train", train);
  }
};

// The message of the config Error that `f` throws, or "" if it throws none.
template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 2);
    return e.what();
  }
  return "";
}

Top parse(const std::string& text) { return config::from_json<Top>(Json::parse(text), "t.json"); }

TEST(Config, MissingKeysKeepDefaults) {
  const Top t = parse(R"({"version": 1, "camera": {"width": 1224}})");
  EXPECT_EQ(t.camera.width, 1224);
  EXPECT_DOUBLE_EQ(t.camera.hfov_deg, 37.0);
  EXPECT_EQ(t.train.epochs, 3);
}

TEST(Config, UnknownKeyNamesItAndSuggests) {
  const std::string m = error_of([] { parse(R"({"version": 1, "trian": {}})"); });
  EXPECT_NE(m.find("t.json: trian: unknown key"), std::string::npos) << m;
  EXPECT_NE(m.find("did you mean 'train'"), std::string::npos) << m;
  const std::string nested = error_of([] { parse(R"({"camera": {"widht": 3}})"); });
  EXPECT_NE(nested.find("camera.widht: unknown key"), std::string::npos) << nested;
}

TEST(Config, WrongTypeNamesPathAndExpectedType) {
  EXPECT_EQ(error_of([] { parse(R"({"camera": {"width": "wide"}})"); }),
            "t.json: camera.width: expected an integer, got \"wide\" (a string)");
  EXPECT_EQ(error_of([] { parse(R"({"camera": {"width": 3.5}})"); }),
            "t.json: camera.width: expected an integer, got 3.5 (a number)");
  EXPECT_EQ(error_of([] { parse(R"({"train": {"resume": 1}})"); }),
            "t.json: train.resume: expected true or false, got 1 (an integer)");
  EXPECT_EQ(error_of([] { parse(R"({"camera": []})"); }),
            "t.json: camera: expected an object, got [] (a list)");
}

TEST(Config, RangeAndChoiceChecks) {
  EXPECT_EQ(error_of([] { parse(R"({"camera": {"hfov_deg": -5}})"); }),
            "t.json: camera.hfov_deg: expected a value in [1, 179], got -5 (an integer)");
  EXPECT_EQ(error_of([] { parse(R"({"camera": {"width": 8}})"); }),
            "t.json: camera.width: expected a value >= 16, got 8 (an integer)");
  EXPECT_EQ(
      error_of([] { parse(R"({"camera": {"model": "orthographic"}})"); }),
      "t.json: camera.model: expected one of pinhole, fisheye, got \"orthographic\" (a string)");
  EXPECT_EQ(error_of([] { parse(R"({"train": {"weights": [1, -2]}})"); }),
            "t.json: train.weights[1]: expected a value >= 0, got -2 (an integer)");
}

TEST(Config, VersionMismatchIsAnError) {
  EXPECT_EQ(error_of([] { parse(R"({"version": 2})"); }),
            "t.json: version: this build reads config version 1, got 2 (an integer)");
}

TEST(Config, OverridesApplyAndAreChecked) {
  const Top t = config::load<Top>(std::nullopt, {"camera.width=1224", "train.weights=[2, 3]",
                                                 "camera.model=fisheye", "train.resume=true"});
  EXPECT_EQ(t.camera.width, 1224);
  EXPECT_EQ(t.train.weights, (std::vector<double>{2, 3}));
  EXPECT_EQ(t.camera.model, "fisheye");
  EXPECT_TRUE(t.train.resume);
  EXPECT_EQ(error_of([] { config::load<Top>(std::nullopt, {"camera.widht=3"}); }).substr(0, 50),
            "--set camera.widht: camera.widht: unknown key (did");
  EXPECT_EQ(error_of([] { config::load<Top>(std::nullopt, {"camera.width=0"}); }),
            "--set: camera.width: expected a value >= 16, got 0 (an integer)");
  EXPECT_NE(error_of([] { config::load<Top>(std::nullopt, {"camera"}); }).find("key.path=value"),
            std::string::npos);
}

TEST(Config, FileThenOverridesRoundTrip) {
  const fs::path dir = fs::temp_directory_path() / "airtrack_config_test";
  fs::create_directories(dir);
  const fs::path file = dir / "c.json";
  // Comments are allowed in config files.
  write_file_atomic(file, R"({"version": 1, // a preset
                             "camera": {"width": 320}, "train": {"epochs": 7}})");
  const Top t = config::load<Top>(file, {"train.epochs=9"});
  EXPECT_EQ(t.camera.width, 320);
  EXPECT_EQ(t.train.epochs, 9);
  // The resolved config reads back to the same values, in declaration order.
  const Json resolved = config::to_json(t);
  EXPECT_EQ(resolved.begin().key(), "version");
  const Top again = config::from_json<Top>(resolved, "resolved");
  EXPECT_EQ(config::to_json(again), resolved);
  EXPECT_EQ(resolved["train"]["epochs"], 9);

  write_file_atomic(file, "{\"camera\": {\"width\": 320,}}");
  const std::string m = error_of([&] { config::load<Top>(file); });
  EXPECT_NE(m.find(file.string() + ": parse error at line 1"), std::string::npos) << m;
  fs::remove_all(dir);
}

// Found by fuzz/config.cpp: a number JSON cannot hold escaped as a bare out_of_range exception
// (no file named), from the file and from `--set`.
TEST(Config, ANumberTooLargeIsAnErrorNamingTheFileOrTheKey) {
  const fs::path dir = fs::temp_directory_path() / "airtrack_config_test_big";
  fs::create_directories(dir);
  const fs::path file = dir / "c.json";
  write_file_atomic(file, R"({"camera": {"width": 1e999}})");
  const std::string m = error_of([&] { config::load<Top>(file); });
  EXPECT_EQ(m.rfind(file.string() + ": number overflow parsing '1e999'", 0), 0u) << m;
  EXPECT_EQ(error_of([] { config::load<Top>(std::nullopt, {"camera.hfov_deg=1e999"}); }),
            "--set: camera.hfov_deg: expected a number, got \"1e999\" (a string)");
  fs::remove_all(dir);
}

// Invalid UTF-8 in a `--set` value (the one way into a tree that the JSON lexer did not check)
// is shown replaced in the message, not thrown as a JSON type error.
TEST(Config, InvalidUtf8InAValueIsShownNotThrown) {
  EXPECT_EQ(
      error_of([] { config::load<Top>(std::nullopt, {"camera.model=\xff"}); }),
      "--set: camera.model: expected one of pinhole, fisheye, got \"\xef\xbf\xbd\" (a string)");
}

}  // namespace
}  // namespace airtrack
