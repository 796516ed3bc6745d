#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "diffusion/text.hpp"
#include "formats/error.hpp"

namespace h3d::diffusion {
namespace {

std::vector<corpus::Caption> captions() {
  return corpus::parse_captions(
      "a person raises the right arm.#a/DET person/NOUN raise/VERB the/DET right/ADJ arm/NOUN#0.0#0.0\n"
      "someone is walking forward and waving.#someone/PRON be/AUX walk/VERB forward/ADV and/CCONJ "
      "wave/VERB#0.0#0.0\n"
      "the man kicks with his left leg#the/DET man/NOUN kick/VERB with/ADP his/DET left/ADJ "
      "leg/NOUN#0.0#0.0\n"
      "a person steps up.#a/DET person/NOUN step/VERB up/ADP#0.0#0.0\n",
      "captions.txt");
}

TEST(DiffusionText, SplitWords) {
  EXPECT_EQ(split_words("A person's arm, RAISED."),
            (std::vector<std::string>{"a", "person's", "arm", "raised"}));
  EXPECT_TRUE(split_words(" ,.; ").empty());
}

TEST(DiffusionText, VocabularyFromTokensAndWrittenForms) {
  const Vocabulary v = Vocabulary::build(captions());
  // Lemmas of the tokens, sorted, no written forms.
  EXPECT_GE(v.id("raise"), 0);
  EXPECT_EQ(v.id("raises"), -1);
  // Single lemmas sorted, then the pairs seen twice ("a+person") sorted.
  const auto first_pair = std::find_if(v.words().begin(), v.words().end(), [](const std::string& w) {
    return w.find('+') != std::string::npos;
  });
  EXPECT_TRUE(std::is_sorted(v.words().begin(), first_pair));
  EXPECT_TRUE(std::is_sorted(first_pair, v.words().end()));
  EXPECT_GE(v.id("a+person"), 0);
  EXPECT_EQ(v.id("person+raise"), -1);  // once only
  // Learned from the aligned captions.
  EXPECT_EQ(v.lemma("raises"), "raise");
  EXPECT_EQ(v.lemma("is"), "be");
  EXPECT_EQ(v.lemma("walking"), "walk");
  // Suffix rules for forms never seen: "raising" (e dropped), "kicked", "stepping" (doubled).
  EXPECT_EQ(v.lemma("raising"), "raise");
  EXPECT_EQ(v.lemma("kicked"), "kick");
  EXPECT_EQ(v.lemma("stepping"), "step");
  EXPECT_EQ(v.lemma("arms"), "arm");
  EXPECT_EQ(v.lemma("legs"), "leg");
  std::vector<std::string> unknown;
  const auto ids = v.ids("A person raises the right arm and juggles", &unknown);
  std::vector<int> expect;
  for (const char* w : {"a", "person", "raise", "the", "right", "arm", "and", "a+person"})
    expect.push_back(v.id(w));
  EXPECT_EQ(ids, expect);
  EXPECT_EQ(unknown, (std::vector<std::string>{"juggles"}));
  // A caption's ids come from its tokens.
  EXPECT_EQ(v.ids(captions()[0]), (std::vector<int>{v.id("a"), v.id("person"), v.id("raise"),
                                                     v.id("the"), v.id("right"), v.id("arm"),
                                                     v.id("a+person")}));
  // Without tokens, from the text's words through the lemma table.
  corpus::Caption raw;
  raw.text = "The man raises his leg";
  EXPECT_EQ(v.ids(raw), (std::vector<int>{v.id("the"), v.id("man"), v.id("raise"), v.id("his"),
                                           v.id("leg")}));
}

TEST(DiffusionText, IdfWeightsRareWordsOverCommonOnes) {
  const Vocabulary v = Vocabulary::build(captions());
  ASSERT_EQ(v.idf().size(), v.size());
  // "a" in 2 of 4 captions, "kick" in 1: log(5/3) + 1 and log(5/2) + 1.
  EXPECT_NEAR(v.idf()[v.id("a")], std::log(5.0 / 3) + 1, 1e-12);
  EXPECT_NEAR(v.idf()[v.id("kick")], std::log(5.0 / 2) + 1, 1e-12);
  Vocabulary w = v;
  EXPECT_THROW(w.set_idf({1.0}), Error);
}

TEST(DiffusionText, MinCount) {
  const Vocabulary v = Vocabulary::build(captions(), 2);
  EXPECT_GE(v.id("person"), 0);  // twice
  EXPECT_EQ(v.id("kick"), -1);   // once
}

TEST(DiffusionText, SerializeRoundTripAndDamage) {
  const Vocabulary v = Vocabulary::build(captions());
  const Vocabulary w = Vocabulary::deserialize(v.serialize(), "gen.npz");
  EXPECT_EQ(w.words(), v.words());
  EXPECT_EQ(w.lemma("raises"), "raise");
  EXPECT_EQ(w.serialize(), v.serialize());
  EXPECT_THROW(Vocabulary::deserialize("arm\nleg", "gen.npz"), Error);          // truncated
  EXPECT_THROW(Vocabulary::deserialize("arm\narm\n\n", "gen.npz"), Error);      // twice
  EXPECT_THROW(Vocabulary::deserialize("arm\n\nlegs=leg\n", "gen.npz"), Error);  // unknown lemma
  try {
    Vocabulary::deserialize("a b\n\n", "gen.npz");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("gen.npz"), std::string::npos);
  }
}

}  // namespace
}  // namespace h3d::diffusion
