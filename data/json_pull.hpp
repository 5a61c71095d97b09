#pragma once
// A streaming JSON pull parser over a buffered file: the AOT reader's (data/aot.cpp), which
// walks `groundtruth.json` token by token without building a document. Header-only so that the
// per-token calls inline into the reader.

#include <fcntl.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.hpp"
#include "core/progress.hpp"

namespace airtrack::data {

// Hand-written rather than nlohmann's SAX interface: a million entities must parse in about a
// second (a fifth of Python's json.load, bench/reader.sh), keys are matched in place without
// building events, and Python's NaN / Infinity tokens are ordinary numbers here. Strings and
// numbers are copied out as they are scanned, so a token may straddle buffer refills and the
// buffer never grows.
class JsonPull {
 public:
  enum class Kind { kObject, kArray, kString, kNumber, kTrue, kFalse, kNull };

  JsonPull(const std::filesystem::path& file, std::string display_name, Progress* progress)
      : name_(std::move(display_name)), progress_(progress), buf_(kBufferSize) {
    fd_ = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) input_error(name_ + ": cannot open: " + std::strerror(errno));
    p_ = end_ = buf_.data();
  }
  ~JsonPull() {
    if (fd_ >= 0) ::close(fd_);
  }
  JsonPull(const JsonPull&) = delete;
  JsonPull& operator=(const JsonPull&) = delete;

  /// Set by the schema reader so that a syntax error also says which entity it is in.
  std::function<std::string()> where;

  std::int64_t offset() const { return consumed_ + (p_ - buf_.data()); }

  /// The kind of the next value (whitespace skipped); a syntax error if none starts here.
  Kind peek() {
    const int c = skip_ws();
    switch (c) {
      case '{':
        return Kind::kObject;
      case '[':
        return Kind::kArray;
      case '"':
        return Kind::kString;
      case 't':
        return Kind::kTrue;
      case 'f':
        return Kind::kFalse;
      case 'n':
        return Kind::kNull;
      case '-':
      case 'N':
      case 'I':
        return Kind::kNumber;
      default:
        if (c >= '0' && c <= '9') return Kind::kNumber;
        if (c < 0) syntax_error("unexpected end of file, expected a value");
        syntax_error(std::string("unexpected ") + printable(c) + ", expected a value");
    }
  }

  void begin_object() { expect('{'); }
  void begin_array() { expect('['); }

  /// The next key of the current object into `key`; false (and the `}` consumed) at its end.
  /// `first` starts true for each object.
  bool next_key(bool& first, std::string& key) {
    int c = skip_ws();
    if (c == '}') {
      ++p_;
      return false;
    }
    if (!first) {
      if (c != ',') syntax_error(std::string("expected ',' or '}', got ") + printable(c));
      ++p_;
      c = skip_ws();
    }
    first = false;
    if (c != '"') syntax_error(std::string("expected a key string, got ") + printable(c));
    read_string(key);
    expect(':');
    return true;
  }

  /// True when another element of the current array follows; false (`]` consumed) at its end.
  bool next_element(bool& first) {
    int c = skip_ws();
    if (c == ']') {
      ++p_;
      return false;
    }
    if (!first) {
      if (c != ',') syntax_error(std::string("expected ',' or ']', got ") + printable(c));
      ++p_;
    }
    first = false;
    return true;
  }

  void read_string(std::string& out) {
    expect('"');
    out.clear();
    for (;;) {
      const char* s = p_;
      while (s < end_ && *s != '"' && *s != '\\' && static_cast<unsigned char>(*s) >= 0x20) ++s;
      out.append(p_, s);
      p_ = s;
      if (s == end_) {
        if (!fill()) syntax_error("unterminated string");
        continue;
      }
      const char c = *p_++;
      if (c == '"') return;
      if (c != '\\') syntax_error("control character in a string");
      read_escape(out);
    }
  }

  /// A number token: the value, and the integer when the token is one (no fraction, exponent,
  /// NaN or Infinity, and within int64). `text` is the token as written, for messages.
  struct Number {
    double value = 0;
    bool is_integer = false;
    std::int64_t integer = 0;
    std::string_view text;
  };

  Number read_number() {
    skip_ws();
    Number n;
    int len = 0;
    // Python's non-standard tokens.
    int c = peek_char();
    const bool negative = c == '-';
    if (negative) num_[len++] = char(get_char()), c = peek_char();
    if (c == 'N' || c == 'I') {
      while (len < kMaxNumber && std::isalpha(peek_char())) num_[len++] = char(get_char());
      n.text = std::string_view(num_, std::size_t(len));
      const std::string_view word = n.text.substr(negative ? 1 : 0);
      if (word == "Infinity")
        n.value = negative ? -std::numeric_limits<double>::infinity()
                           : std::numeric_limits<double>::infinity();
      else if (word == "NaN" && !negative)
        n.value = std::numeric_limits<double>::quiet_NaN();
      else
        syntax_error("invalid token '" + std::string(n.text) + "'");
      return n;
    }
    bool integral = true;
    for (;;) {
      c = peek_char();
      if ((c >= '0' && c <= '9') || c == '-' || c == '+') {
      } else if (c == '.' || c == 'e' || c == 'E') {
        integral = false;
      } else {
        break;
      }
      if (len == kMaxNumber) syntax_error("number too long");
      num_[len++] = char(get_char());
    }
    n.text = std::string_view(num_, std::size_t(len));
    if (!valid_number(n.text)) syntax_error("invalid number '" + std::string(n.text) + "'");
    const char* first = num_;
    const char* last = num_ + len;
    if (integral) {
      auto r = std::from_chars(first, last, n.integer);
      if (r.ec == std::errc() && r.ptr == last) {
        n.is_integer = true;
        n.value = double(n.integer);
        return n;
      }
    }
    auto r = std::from_chars(first, last, n.value);
    if (r.ec == std::errc::result_out_of_range)
      n.value = n.text[0] == '-' ? -std::numeric_limits<double>::infinity()
                                 : std::numeric_limits<double>::infinity();
    else if (r.ec != std::errc() || r.ptr != last)
      syntax_error("invalid number '" + std::string(n.text) + "'");
    return n;
  }

  void skip_value() { render(nullptr, 0, 0); }

  /// Reads the next value and returns it as compact JSON text, cut at `max_chars`, for error
  /// messages (the rest of the value is skipped).
  std::string capture_value(std::size_t max_chars = 60) {
    std::string out;
    render(&out, max_chars, 0);
    if (out.size() > max_chars) out = out.substr(0, max_chars - 3) + "...";
    return out;
  }

  /// Only whitespace may follow the top-level value.
  void expect_end() {
    const int c = skip_ws();
    if (c >= 0)
      syntax_error(std::string("unexpected ") + printable(c) + " after the top-level value");
  }

  [[noreturn]] void syntax_error(const std::string& what) {
    std::string m = name_ + ": line " + std::to_string(line_) + ", column " +
                    std::to_string(offset() - line_start_ + 1) + " (byte " +
                    std::to_string(offset()) + "): " + what;
    if (where) {
      const std::string w = where();
      if (!w.empty()) m += " (in " + w + ")";
    }
    input_error(m);
  }

 private:
#ifdef AIRTRACK_FUZZ_SMALL_BUFFERS
  // The fuzz build (fuzz/CMakeLists.txt): most tokens straddle a refill, and no 1 MiB buffer is
  // cleared per input.
  static constexpr std::size_t kBufferSize = 7;
#else
  static constexpr std::size_t kBufferSize = 1 << 20;
#endif
  static constexpr int kMaxNumber = 64;
  static constexpr int kMaxDepth = 256;

  static std::string printable(int c) {
    if (c < 0) return "end of file";
    if (c >= 0x20 && c < 0x7f) return std::string("'") + char(c) + "'";
    char b[16];
    std::snprintf(b, sizeof b, "0x%02x", unsigned(c) & 0xffu);
    return b;
  }

  // JSON's number grammar: -?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?
  static bool valid_number(std::string_view t) {
    std::size_t i = 0;
    auto digits = [&] {
      const std::size_t s = i;
      while (i < t.size() && t[i] >= '0' && t[i] <= '9') ++i;
      return i > s;
    };
    if (i < t.size() && t[i] == '-') ++i;
    if (i < t.size() && t[i] == '0')
      ++i;
    else if (!digits())
      return false;
    if (i < t.size() && t[i] == '.') {
      ++i;
      if (!digits()) return false;
    }
    if (i < t.size() && (t[i] == 'e' || t[i] == 'E')) {
      ++i;
      if (i < t.size() && (t[i] == '+' || t[i] == '-')) ++i;
      if (!digits()) return false;
    }
    return i == t.size();
  }

  bool fill() {
    consumed_ += end_ - buf_.data();
    p_ = end_ = buf_.data();
    for (;;) {
      const ssize_t n = ::read(fd_, buf_.data(), buf_.size());
      if (n < 0) {
        if (errno == EINTR) continue;
        input_error(name_ + ": read failed at byte " + std::to_string(consumed_) + ": " +
                    std::strerror(errno));
      }
      end_ = buf_.data() + n;
      if (progress_ && n > 0) progress_->advance(n);
      return n > 0;
    }
  }

  int peek_char() {
    if (p_ == end_ && !fill()) return -1;
    return static_cast<unsigned char>(*p_);
  }
  int get_char() {
    if (p_ == end_ && !fill()) syntax_error("unexpected end of file");
    return static_cast<unsigned char>(*p_++);
  }

  int skip_ws() {
    for (;;) {
      while (p_ < end_) {
        const char c = *p_;
        if (c == ' ' || c == '\t' || c == '\r') {
          ++p_;
        } else if (c == '\n') {
          ++p_;
          ++line_;
          line_start_ = offset();
        } else {
          return static_cast<unsigned char>(c);
        }
      }
      if (!fill()) return -1;
    }
  }

  void expect(char want) {
    const int c = skip_ws();
    if (c != static_cast<unsigned char>(want))
      syntax_error(std::string("expected '") + want + "', got " + printable(c));
    ++p_;
  }

  int hex4() {
    int v = 0;
    for (int i = 0; i < 4; ++i) {
      const int c = get_char();
      v <<= 4;
      if (c >= '0' && c <= '9')
        v |= c - '0';
      else if (c >= 'a' && c <= 'f')
        v |= c - 'a' + 10;
      else if (c >= 'A' && c <= 'F')
        v |= c - 'A' + 10;
      else
        syntax_error("invalid \\u escape");
    }
    return v;
  }

  void read_escape(std::string& out) {
    const int c = get_char();
    switch (c) {
      case '"':
      case '\\':
      case '/':
        out += char(c);
        return;
      case 'b':
        out += '\b';
        return;
      case 'f':
        out += '\f';
        return;
      case 'n':
        out += '\n';
        return;
      case 'r':
        out += '\r';
        return;
      case 't':
        out += '\t';
        return;
      case 'u': {
        std::uint32_t cp = std::uint32_t(hex4());
        if (cp >= 0xD800 && cp < 0xDC00) {
          if (get_char() != '\\' || get_char() != 'u') syntax_error("unpaired surrogate");
          const std::uint32_t lo = std::uint32_t(hex4());
          if (lo < 0xDC00 || lo >= 0xE000) syntax_error("unpaired surrogate");
          cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
        }
        if (cp < 0x80) {
          out += char(cp);
        } else if (cp < 0x800) {
          out += char(0xC0 | (cp >> 6));
          out += char(0x80 | (cp & 0x3F));
        } else if (cp < 0x10000) {
          out += char(0xE0 | (cp >> 12));
          out += char(0x80 | ((cp >> 6) & 0x3F));
          out += char(0x80 | (cp & 0x3F));
        } else {
          out += char(0xF0 | (cp >> 18));
          out += char(0x80 | ((cp >> 12) & 0x3F));
          out += char(0x80 | ((cp >> 6) & 0x3F));
          out += char(0x80 | (cp & 0x3F));
        }
        return;
      }
      default:
        syntax_error("invalid escape '\\" + std::string(1, char(c)) + "'");
    }
  }

  void literal(const char* word) {
    for (const char* w = word; *w; ++w)
      if (get_char() != static_cast<unsigned char>(*w))
        syntax_error(std::string("invalid literal, expected '") + word + "'");
  }

  // Skips the next value, appending its compact text to `out` (when given) up to `max` chars.
  void render(std::string* out, std::size_t max, int depth) {
    if (depth > kMaxDepth) syntax_error("nesting deeper than " + std::to_string(kMaxDepth));
    auto put = [&](std::string_view s) {
      if (out && out->size() <= max) out->append(s);
    };
    switch (peek()) {
      case Kind::kObject: {
        begin_object();
        put("{");
        bool first = true, any = false;
        while (next_key(first, scratch_)) {
          if (any) put(", ");
          any = true;
          put("\"");
          put(scratch_);
          put("\": ");
          render(out, max, depth + 1);
        }
        put("}");
        return;
      }
      case Kind::kArray: {
        begin_array();
        put("[");
        bool first = true, any = false;
        while (next_element(first)) {
          if (any) put(", ");
          any = true;
          render(out, max, depth + 1);
        }
        put("]");
        return;
      }
      case Kind::kString:
        read_string(scratch_);
        put("\"");
        put(scratch_);
        put("\"");
        return;
      case Kind::kNumber:
        put(read_number().text);
        return;
      case Kind::kTrue:
        literal("true");
        put("true");
        return;
      case Kind::kFalse:
        literal("false");
        put("false");
        return;
      case Kind::kNull:
        literal("null");
        put("null");
        return;
    }
  }

  std::string name_;
  Progress* progress_;
  int fd_ = -1;
  std::vector<char> buf_;
  const char* p_;
  const char* end_;
  std::int64_t consumed_ = 0;  // bytes before buf_[0]
  std::int64_t line_ = 1, line_start_ = 0;
  char num_[kMaxNumber];
  std::string scratch_;
};

/// "an object", "a list", ... for type errors.
inline const char* kind_name(JsonPull::Kind k) {
  switch (k) {
    case JsonPull::Kind::kObject:
      return "an object";
    case JsonPull::Kind::kArray:
      return "a list";
    case JsonPull::Kind::kString:
      return "a string";
    case JsonPull::Kind::kNumber:
      return "a number";
    case JsonPull::Kind::kTrue:
    case JsonPull::Kind::kFalse:
      return "a boolean";
    case JsonPull::Kind::kNull:
      return "null";
  }
  return "a value";
}

}  // namespace airtrack::data
