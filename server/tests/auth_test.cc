#include "auth.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "absl/status/status.h"

namespace vo::server {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kAliceToken[] = "alice-0123456789abcdef";
constexpr char kBobToken[] = "bob-0123456789abcdef-longer";

TokenTable AliceAndBob() {
  absl::StatusOr<TokenTable> table = TokenTable::Parse(
      "# robots\n"
      "\n"
      "alice alice-0123456789abcdef\n"
      "  bob\tbob-0123456789abcdef-longer  \r\n"
      "   # indented comment\n"
      "alice alice-rotated-0123456789\n");
  EXPECT_TRUE(table.ok()) << table.status();
  return *std::move(table);
}

TEST(TokenTable, ParsesPairsSkippingCommentsAndBlankLines) {
  const TokenTable table = AliceAndBob();
  EXPECT_EQ(table.size(), 3u);
}

TEST(TokenTable, AuthenticateReturnsThePrincipalOfTheToken) {
  const TokenTable table = AliceAndBob();
  EXPECT_EQ(table.Authenticate(std::string("Bearer ") + kAliceToken).value_or("?"), "alice");
  EXPECT_EQ(table.Authenticate(std::string("Bearer ") + kBobToken).value_or("?"), "bob");
  // Both of alice's tokens (rotation), and the scheme is case-insensitive.
  EXPECT_EQ(table.Authenticate("bearer alice-rotated-0123456789").value_or("?"), "alice");
  EXPECT_EQ(table.Authenticate(std::string("BEARER ") + kBobToken).value_or("?"), "bob");
}

TEST(TokenTable, UnknownOrMalformedCredentialsAreUnauthenticated) {
  const TokenTable table = AliceAndBob();
  const std::string alice = kAliceToken;
  for (const std::string& value :
       {std::string(), std::string("Bearer"), std::string("Bearer "), alice, "Basic " + alice,
        "Bearer " + alice.substr(0, alice.size() - 1),  // a prefix
        "Bearer " + alice + "x",                        // longer
        "Bearer " + std::string(alice.size(), 'a'),     // same length
        std::string("Bearer alice")}) {                 // the principal
    absl::StatusOr<std::string> principal = table.Authenticate(value);
    EXPECT_EQ(principal.status().code(), absl::StatusCode::kUnauthenticated) << value;
    // Never echo what was presented.
    if (value.size() > 8) {
      EXPECT_THAT(principal.status().message(), Not(HasSubstr(value)));
    }
  }
}

TEST(TokenTable, MalformedLinesAreInvalidArgumentNamingTheLine) {
  struct Case {
    const char* text;
    const char* expected;
  };
  for (const Case& c : {
           Case{"alice alice-0123456789abcdef\nbob\n",
                "line 2: expected 'principal token', got 1 fields"},
           Case{"# c\n\ncarol tok-0123456789abcdef extra\n",
                "line 3: expected 'principal token', got 3 fields"},
           Case{"dave short\n", "line 1: the token of principal 'dave' has 5 characters"},
           Case{"erin same-0123456789abcdef\nfrank same-0123456789abcdef\n",
                "line 2: the token of principal 'frank' is already used"},
           Case{"# only comments\n\n", "no 'principal token' lines"},
           Case{"", "no 'principal token' lines"},
       }) {
    absl::StatusOr<TokenTable> table = TokenTable::Parse(c.text);
    ASSERT_FALSE(table.ok()) << c.text;
    EXPECT_EQ(table.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(table.status().message(), HasSubstr(c.expected));
    // Error messages never carry a token.
    EXPECT_THAT(table.status().message(), Not(HasSubstr("0123456789abcdef")));
  }
}

TEST(TokenTable, LoadFileNamesAnUnreadableFile) {
  absl::StatusOr<TokenTable> table = TokenTable::LoadFile("/nonexistent/tokens.txt");
  EXPECT_EQ(table.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(table.status().message(), HasSubstr("/nonexistent/tokens.txt"));
}

}  // namespace
}  // namespace vo::server
