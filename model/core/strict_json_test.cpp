#include "model/core/strict_json.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <limits>
#include <string>

namespace mambabev {
namespace {

using nlohmann::json;
using nlohmann::ordered_json;

// Returns the JsonParseError of `text`, failing the test if it parses.
JsonParseError ParseFailure(const std::string& text) {
  try {
    ParseStrictJson(text);
  } catch (const JsonParseError& e) {
    return e;
  }
  ADD_FAILURE() << "parsed without error: " << text;
  return JsonParseError(0, 0, "none");
}

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "in: " << (text)

TEST(StrictJsonTest, ParsesScalars) {
  EXPECT_TRUE(ParseStrictJson("null").is_null());
  EXPECT_TRUE(ParseStrictJson(" true ").get<bool>());
  EXPECT_FALSE(ParseStrictJson("false").get<bool>());
  EXPECT_EQ(ParseStrictJson("\"hi\"").get<std::string>(), "hi");
  EXPECT_EQ(ParseStrictJson("-0").get<int64_t>(), 0);
  EXPECT_DOUBLE_EQ(ParseStrictJson("2.5e-3").get<double>(), 0.0025);
  EXPECT_DOUBLE_EQ(ParseStrictJson("-1E2").get<double>(), -100.0);
}

TEST(StrictJsonTest, IntegersAreExactInt64AndEverythingElseADouble) {
  const json max = ParseStrictJson("9223372036854775807");
  ASSERT_TRUE(max.is_number_integer());
  EXPECT_EQ(max.get<int64_t>(), std::numeric_limits<int64_t>::max());
  EXPECT_EQ(ParseStrictJson("-9223372036854775808").get<int64_t>(),
            std::numeric_limits<int64_t>::min());
  // 2^53 + 1 is not representable as a double; it must survive as an integer.
  EXPECT_EQ(ParseStrictJson("9007199254740993").get<int64_t>(), 9007199254740993LL);
  // Beyond int64 (nlohmann alone would keep uint64) and anything with a fraction or exponent is
  // a double, nested too.
  EXPECT_TRUE(ParseStrictJson("9223372036854775808").is_number_float());
  EXPECT_TRUE(ParseStrictJson("[18446744073709551615]")[0].is_number_float());
  EXPECT_TRUE(ParseStrictJson(R"({"a": {"b": 18446744073709551616}})")["a"]["b"].is_number_float());
  EXPECT_TRUE(ParseStrictJson("-9223372036854775809").is_number_float());
  EXPECT_TRUE(ParseStrictJson("1.0").is_number_float());
  EXPECT_TRUE(ParseStrictJson("1e0").is_number_float());
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("9223372036854775808")), "number");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("7")), "integer");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("7.5")), "number");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("true")), "bool");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("null")), "null");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("[]")), "array");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("{}")), "object");
  EXPECT_STREQ(JsonTypeName(ParseStrictJson("\"\"")), "string");
}

TEST(StrictJsonTest, DecodesEscapesToUtf8) {
  EXPECT_EQ(ParseStrictJson(R"("a\"b\\c\/d\b\f\n\r\t")").get<std::string>(),
            "a\"b\\c/d\b\f\n\r\t");
  EXPECT_EQ(ParseStrictJson(R"("\u0041\u00e9\u20AC")").get<std::string>(), "A\xc3\xa9\xe2\x82\xac");
  // U+1F600 as a surrogate pair -> 4-byte UTF-8.
  EXPECT_EQ(ParseStrictJson(R"("\ud83d\ude00")").get<std::string>(), "\xf0\x9f\x98\x80");
  // Raw UTF-8 passes through.
  EXPECT_EQ(ParseStrictJson("\"\xc3\xa9\"").get<std::string>(), "\xc3\xa9");
}

TEST(StrictJsonTest, OrderedJsonKeepsDocumentOrder) {
  const ordered_json v = ParseStrictJson<ordered_json>(R"({"z": 1, "a": [true, null], "m": {}})");
  std::vector<std::string> keys;
  for (const auto& [key, unused] : v.items()) keys.push_back(key);
  EXPECT_EQ(keys, (std::vector<std::string>{"z", "a", "m"}));
  EXPECT_EQ(v.dump(), R"({"z":1,"a":[true,null],"m":{}})");
}

TEST(StrictJsonTest, ErrorsCarryLineAndColumnOfTheOffendingByte) {
  // nlohmann itself says "column 0" here (after the number's look-ahead); the byte is counted.
  const JsonParseError e = ParseFailure("{\n  \"a\": 1,\n  \"b\" 2\n}");
  EXPECT_EQ(e.line(), 3);
  EXPECT_EQ(e.column(), 7);
  EXPECT_STREQ(e.what(),
               "line 3, column 7: syntax error while parsing object separator - unexpected "
               "number literal; expected ':'");
  const JsonParseError key = ParseFailure("{\n  \"bev_h\": 50,\n}\n");
  EXPECT_STREQ(key.what(),
               "line 3, column 1: syntax error while parsing object key - unexpected '}'; "
               "expected string literal");
}

TEST(StrictJsonTest, RejectsTrailingCommaAndGarbage) {
  const JsonParseError comma = ParseFailure("[1, 2,]");
  EXPECT_EQ(comma.column(), 7);
  EXPECT_CONTAINS(comma.what(), "unexpected ']'");

  const JsonParseError extra = ParseFailure("{} x");
  EXPECT_EQ(extra.column(), 4);
  EXPECT_CONTAINS(extra.what(), "expected end of input");

  EXPECT_CONTAINS(ParseFailure("[1, 2").what(), "unexpected end of input");
  EXPECT_CONTAINS(ParseFailure("/* comment */ 1").what(), "line 1, column 1:");
  EXPECT_CONTAINS(ParseFailure("\xEF\xBB\xBF{}").what(),
                  "line 1, column 1: unexpected byte order mark");
}

TEST(StrictJsonTest, RejectsNonJsonNumbersAndLiterals) {
  EXPECT_EQ(ParseFailure("01").column(), 2);
  EXPECT_EQ(ParseFailure("1.").column(), 3);
  EXPECT_EQ(ParseFailure("-").column(), 2);
  EXPECT_EQ(ParseFailure("1e").column(), 3);
  EXPECT_EQ(ParseFailure("+1").column(), 1);
  EXPECT_EQ(ParseFailure("NaN").column(), 1);
  EXPECT_EQ(ParseFailure("Infinity").column(), 1);
  EXPECT_EQ(ParseFailure("tru").column(), 4);
  EXPECT_STREQ(ParseFailure("1e999").what(),
               "line 1, column 5: number overflow parsing '1e999'");  // beyond double
  EXPECT_EQ(ParseFailure("").line(), 1);
}

TEST(StrictJsonTest, RejectsBadStrings) {
  EXPECT_CONTAINS(ParseFailure("\"a\nb\"").what(), "control character");
  EXPECT_CONTAINS(ParseFailure(R"("\x")").what(), "forbidden character after backslash");
  EXPECT_CONTAINS(ParseFailure(R"("\u12G4")").what(), "4 hex digits");
  EXPECT_CONTAINS(ParseFailure(R"("\ud83d")").what(), "must be followed by U+DC00..U+DFFF");
  EXPECT_CONTAINS(ParseFailure(R"("\ude00")").what(), "must follow U+D800..U+DBFF");
  // Ill-formed UTF-8, overlong encodings included; the message shows the bytes escaped.
  EXPECT_STREQ(ParseFailure("\"\xff\"").what(),
               "line 1, column 2: syntax error while parsing value - invalid string: "
               "ill-formed UTF-8 byte; last read: '\"\\xff'");
  EXPECT_CONTAINS(ParseFailure("\"\xc0\xaf\"").what(), "ill-formed UTF-8");
  EXPECT_CONTAINS(ParseFailure("\"\xed\xa0\x80\"").what(), "ill-formed UTF-8");  // a surrogate
  EXPECT_CONTAINS(ParseFailure("\"abc").what(), "missing closing quote");
}

TEST(StrictJsonTest, RejectsDuplicateKeysAtEveryLevel) {
  const JsonParseError dup = ParseFailure(R"({"a": 1, "a": 2})");
  EXPECT_EQ(dup.line(), 1);
  EXPECT_EQ(dup.column(), 10);  // the second "a"
  EXPECT_STREQ(dup.what(), "line 1, column 10: duplicate key \"a\"");
  // In nested objects and inside arrays; an escaped quote does not hide the key's start.
  EXPECT_STREQ(ParseFailure("{\"x\": [{\"k\\\"\": 1,\n \"k\\\"\": 2}]}").what(),
               "line 2, column 2: duplicate key \"k\"\"");
  EXPECT_CONTAINS(ParseFailure(R"({"o": {"a": 1, "b": {}, "a": 3}})").what(), "duplicate key \"a\"");
  // The same key in sibling and nested objects is fine.
  EXPECT_NO_THROW(ParseStrictJson(R"({"a": {"a": 1}, "b": [{"a": 1}, {"a": 2}]})"));
  EXPECT_NO_THROW(ParseStrictJson<ordered_json>(R"({"a": {"a": 1}, "b": {"a": 2}})"));
  EXPECT_THROW(ParseStrictJson<ordered_json>(R"({"a": 1, "a": 1})"), JsonParseError);
}

TEST(StrictJsonTest, RefusesDeepNesting) {
  EXPECT_NO_THROW(ParseStrictJson(std::string(kMaxJsonDepth, '[') + std::string(kMaxJsonDepth, ']')));
  const JsonParseError deep = ParseFailure(std::string(kMaxJsonDepth + 1, '['));
  EXPECT_EQ(deep.column(), kMaxJsonDepth + 1);
  EXPECT_CONTAINS(deep.what(), "nesting depth must be below 256");
  std::string objects;
  for (int i = 0; i <= kMaxJsonDepth; ++i) objects += "{\"a\":";
  EXPECT_CONTAINS(ParseFailure(objects).what(), "nesting depth");
  // A scalar one level below the deepest container is too deep as well.
  EXPECT_CONTAINS(ParseFailure(std::string(kMaxJsonDepth, '[') + "1" +
                               std::string(kMaxJsonDepth, ']'))
                      .what(),
                  "nesting depth");
}

}  // namespace
}  // namespace mambabev
