// The AOT reader's JSON pull parser: tokens, Python's NaN / Infinity, escapes, and syntax errors
// that name the file, line and column.
#include "data/json_pull.hpp"

#include <unistd.h>

#include <cmath>
#include <fstream>

#include <gtest/gtest.h>

namespace airtrack::data {
namespace {

class JsonPullTest : public ::testing::Test {
 protected:
  void SetUp() override {
    file_ = std::filesystem::temp_directory_path() /
            ("airtrack_json_pull_" + std::to_string(::getpid()) + ".json");
  }
  void TearDown() override { std::filesystem::remove(file_); }
  JsonPull open(const std::string& text) {
    std::ofstream(file_, std::ios::binary) << text;
    return JsonPull(file_, "t.json", nullptr);
  }
  std::filesystem::path file_;
};

TEST_F(JsonPullTest, WalksObjectsArraysAndScalars) {
  JsonPull j = open(R"( {"a": [1, -2.5e1, NaN, -Infinity], "b": "x\u00e9\n", "c": true} )");
  ASSERT_EQ(j.peek(), JsonPull::Kind::kObject);
  j.begin_object();
  bool first = true;
  std::string key;
  ASSERT_TRUE(j.next_key(first, key));
  EXPECT_EQ(key, "a");
  j.begin_array();
  bool el = true;
  ASSERT_TRUE(j.next_element(el));
  const JsonPull::Number one = j.read_number();
  EXPECT_TRUE(one.is_integer);
  EXPECT_EQ(one.integer, 1);
  ASSERT_TRUE(j.next_element(el));
  const JsonPull::Number f = j.read_number();
  EXPECT_FALSE(f.is_integer);
  EXPECT_EQ(f.value, -25.0);
  ASSERT_TRUE(j.next_element(el));
  EXPECT_TRUE(std::isnan(j.read_number().value));
  ASSERT_TRUE(j.next_element(el));
  EXPECT_EQ(j.read_number().value, -std::numeric_limits<double>::infinity());
  EXPECT_FALSE(j.next_element(el));
  ASSERT_TRUE(j.next_key(first, key));
  EXPECT_EQ(key, "b");
  std::string s;
  j.read_string(s);
  EXPECT_EQ(s, "x\xc3\xa9\n");  // U+00E9 as UTF-8
  ASSERT_TRUE(j.next_key(first, key));
  EXPECT_EQ(key, "c");
  EXPECT_EQ(j.peek(), JsonPull::Kind::kTrue);
  j.skip_value();
  EXPECT_FALSE(j.next_key(first, key));
  j.expect_end();
}

TEST_F(JsonPullTest, CapturesAValueForMessagesCutAtALength) {
  JsonPull j = open(R"({"k": [1, 2, {"x": null}]})");
  EXPECT_EQ(j.capture_value(), R"({"k": [1, 2, {"x": null}]})");
  JsonPull k = open(R"(["abcdefghijklmnopqrstuvwxyz"])");
  EXPECT_EQ(k.capture_value(12), R"(["abcdefg...)");
}

TEST_F(JsonPullTest, SyntaxErrorsNameLineAndColumn) {
  JsonPull j = open("{\n  \"a\": 1,\n  \"b\" 2\n}");
  j.begin_object();
  bool first = true;
  std::string key;
  ASSERT_TRUE(j.next_key(first, key));
  j.read_number();
  try {
    j.next_key(first, key);
    FAIL() << "expected a syntax error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "t.json: line 3, column 7 (byte 18): expected ':', got '2'");
  }
  JsonPull bad = open("[01]");
  bad.begin_array();
  bool el = true;
  ASSERT_TRUE(bad.next_element(el));
  EXPECT_THROW(bad.read_number(), Error);  // a leading zero is not JSON
}

}  // namespace
}  // namespace airtrack::data
