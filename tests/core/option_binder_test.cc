#include "core/option_binder.h"

#include <gtest/gtest.h>

#include "support/testing.h"

namespace rayfusion {
namespace {

enum class Colour { kRed, kGreen };

// One field of every kind the binder takes.
struct AllKinds {
  bool flag = true;
  int64_t count = 3;
  int small = 7;
  uint64_t seed = 11;
  double rate = 0.5;
  std::string name = "a";
  std::string mode = "fast";
  Colour colour = Colour::kGreen;
  std::vector<int64_t> sizes = {1, 2};
  std::vector<double> weights = {0.25};
  std::vector<std::string> tags = {"x", "y"};
  void Bind(OptionBinder& b) {
    b.Bool("t.flag", &flag, "a flag");
    b.Int("t.count", &count, "a count", 0, 10);
    b.Int("t.small", &small, "an int field", 0, 100);
    b.Int("t.seed", &seed, "an unsigned field", 0, 4294967295.0);
    b.Real("t.rate", &rate, "a rate, per second", 0.0, 1.0);
    b.Str("t.name", &name, "a name");
    b.Choice("t.mode", &mode, "a mode", {"fast", "slow"});
    b.Enum("t.colour", &colour, "an enum", {{"red", Colour::kRed}, {"green", Colour::kGreen}});
    b.Ints("t.sizes", &sizes, "sizes in pixels", 1, 64);
    b.Reals("t.weights", &weights, "weights", 0.0, 1.0);
    b.Strs("t.tags", &tags, "tags");
  }
};

// Reads t.count and t.rate without documenting them (AllKinds owns them).
struct Reader {
  int64_t count = 3;
  double rate = 0.5;
  void Bind(OptionBinder& b) {
    b.Int("t.count", &count);
    b.Real("t.rate", &rate);
  }
};

Config Tree() {
  Config tree;
  OptionBinder b(&tree);
  DeclareOptions<AllKinds>(b);
  return tree;
}

TEST(OptionBinder, DeclaresEachFieldWithItsInitialiserDocRangeAndChoices) {
  const Config tree = Tree();
  EXPECT_EQ(tree.Entries().size(), 11u);
  EXPECT_TRUE(tree.GetBool("t.flag"));
  EXPECT_EQ(tree.GetInt("t.count"), 3);
  EXPECT_EQ(tree.GetInt("t.small"), 7);
  EXPECT_EQ(tree.GetInt("t.seed"), 11);
  EXPECT_DOUBLE_EQ(tree.GetDouble("t.rate"), 0.5);
  EXPECT_EQ(tree.GetString("t.name"), "a");
  EXPECT_EQ(tree.GetString("t.mode"), "fast");
  EXPECT_EQ(tree.GetString("t.colour"), "green");
  EXPECT_EQ(tree.GetIntList("t.sizes"), (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(tree.GetDoubleList("t.weights"), (std::vector<double>{0.25}));
  EXPECT_EQ(tree.GetStringList("t.tags"), (std::vector<std::string>{"x", "y"}));
  const ConfigEntry& count = tree.Entry("t.count");
  EXPECT_EQ(count.doc, "a count");
  EXPECT_EQ(count.min_value, 0.0);
  EXPECT_EQ(count.max_value, 10.0);
  EXPECT_EQ(count.source, "default");
  EXPECT_EQ(tree.Entry("t.mode").choices, (std::vector<std::string>{"fast", "slow"}));
  EXPECT_EQ(tree.Entry("t.colour").choices, (std::vector<std::string>{"red", "green"}));
  EXPECT_EQ(tree.Entry("t.sizes").type, ConfigType::kIntList);
}

TEST(OptionBinder, ReadsBackWhatTheConfigSays) {
  Config cfg = Tree();
  const AllKinds defaults = ReadOptions<AllKinds>(cfg);
  EXPECT_EQ(defaults.count, 3);
  EXPECT_EQ(defaults.colour, Colour::kGreen);
  cfg.MergeOverrides({"t.flag=false", "t.count=9", "t.small=42", "t.seed=4000000000", "t.rate=0.125", "t.name=b",
                      "t.mode=slow", "t.colour=red", "t.sizes=[4, 8, 16]", "t.weights=[0.5, 1]", "t.tags=[z]"});
  const AllKinds o = ReadOptions<AllKinds>(cfg);
  EXPECT_FALSE(o.flag);
  EXPECT_EQ(o.count, 9);
  EXPECT_EQ(o.small, 42);
  EXPECT_EQ(o.seed, 4000000000u);
  EXPECT_DOUBLE_EQ(o.rate, 0.125);
  EXPECT_EQ(o.name, "b");
  EXPECT_EQ(o.mode, "slow");
  EXPECT_EQ(o.colour, Colour::kRed);
  EXPECT_EQ(o.sizes, (std::vector<int64_t>{4, 8, 16}));
  EXPECT_EQ(o.weights, (std::vector<double>{0.5, 1.0}));
  EXPECT_EQ(o.tags, (std::vector<std::string>{"z"}));
  const Reader r = ReadOptions<Reader>(cfg);
  EXPECT_EQ(r.count, 9);
  EXPECT_DOUBLE_EQ(r.rate, 0.125);
}

TEST(OptionBinder, ReadingAWrongTypeOrAnOutOfRangeValueNamesTheKey) {
  Config wrong_type;
  wrong_type.Declare("t.count", 2.5, "a number where the struct has an integer");
  const std::string type_error = testing::ErrorMessageOf([&] { ReadOptions<Reader>(wrong_type); });
  EXPECT_NE(type_error.find("t.count"), std::string::npos) << type_error;
  EXPECT_NE(type_error.find("an integer"), std::string::npos) << type_error;

  // A config whose own declaration is wider than the binding's range.
  Config wide;
  wide.Declare("t.count", int64_t{3}, "doc", 0, 1000);
  wide.Declare("t.rate", 0.5, "doc");
  wide.MergeOverrides({"t.count=500"});
  AllKinds ignored;
  OptionBinder reader(wide);
  const std::string range_error = testing::ErrorMessageOf([&] { reader.Int("t.count", &ignored.count, "a count", 0, 10); });
  EXPECT_NE(range_error.find("config key 't.count' (from command line)"), std::string::npos) << range_error;
  EXPECT_NE(range_error.find("out of range"), std::string::npos) << range_error;

  Config free_mode;
  free_mode.Declare("t.mode", std::string("medium"), "any string");
  OptionBinder choice_reader(free_mode);
  const std::string choice_error =
      testing::ErrorMessageOf([&] { choice_reader.Choice("t.mode", &ignored.mode, "a mode", {"fast", "slow"}); });
  EXPECT_NE(choice_error.find("t.mode"), std::string::npos) << choice_error;
  EXPECT_NE(choice_error.find("not one of"), std::string::npos) << choice_error;

  Config missing;
  EXPECT_THROW(ReadOptions<Reader>(missing), ConfigError);
}

TEST(OptionBinder, AKeyBoundTwiceMustAgreeInTypeAndDefault) {
  Config tree = Tree();
  OptionBinder b(&tree);
  Reader same;
  EXPECT_NO_THROW(same.Bind(b)) << "same type and default, no doc: a second reader of an owned key";

  int64_t other_default = 4;
  const std::string two_defaults = testing::ErrorMessageOf([&] { b.Int("t.count", &other_default); });
  EXPECT_NE(two_defaults.find("t.count"), std::string::npos) << two_defaults;
  EXPECT_NE(two_defaults.find("two defaults"), std::string::npos) << two_defaults;

  double as_number = 3.0;
  const std::string two_types = testing::ErrorMessageOf([&] { b.Real("t.count", &as_number); });
  EXPECT_NE(two_types.find("t.count"), std::string::npos) << two_types;

  int64_t count = 3;
  const std::string two_docs = testing::ErrorMessageOf([&] { b.Int("t.count", &count, "a count", 0, 10); });
  EXPECT_NE(two_docs.find("documented by two bindings"), std::string::npos) << two_docs;
}

TEST(OptionBinder, DeclarationErrors) {
  Config tree;
  OptionBinder b(&tree);
  int64_t count = 3;
  const std::string undocumented = testing::ErrorMessageOf([&] { b.Int("t.count", &count); });
  EXPECT_NE(undocumented.find("without a doc"), std::string::npos) << undocumented;
  int64_t too_big = 20;
  EXPECT_THROW(b.Int("t.big", &too_big, "a default outside its range", 0, 10), ConfigError);
  std::string mode = "medium";
  EXPECT_THROW(b.Choice("t.mode", &mode, "a default outside its choices", {"fast", "slow"}), ConfigError);
  Colour colour = Colour::kRed;
  EXPECT_THROW(b.Enum("t.colour", &colour, "no name for the default", {{"green", Colour::kGreen}}), ConfigError);
  EXPECT_TRUE(b.declaring());
  EXPECT_FALSE(OptionBinder(tree).declaring());
}

}  // namespace
}  // namespace rayfusion
