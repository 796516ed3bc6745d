#pragma once
/// @file
/// @brief The generator's words: a vocabulary built from a corpus's captions, and the mapping of
/// a caption (or a user's free text) to word ids. HumanML3D's captions carry spaCy's lemmatised
/// `word/POS` tokens; a user's text does not, so the vocabulary also learns, from the captions
/// whose words align with their tokens, which written form ("raises", "arms", "walking") is which
/// lemma ("raise", "arm", "walk"), and falls back on English suffix rules for written forms it has
/// not seen. Unknown words are dropped (they carry no id). Besides single lemmas, the vocabulary
/// holds the pairs of adjacent lemmas seen at least twice ("right+arm", "left+leg"): a caption's
/// ids are its lemmas' and then its known pairs', so that a bag of words still tells "raises the
/// right arm" from "raises the left arm" by more than one word of six.

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "formats/corpus.hpp"

namespace h3d::diffusion {

/// @brief Lower-case words of a free text: letters, digits and apostrophes; everything else
/// separates words ("A person's arm, raised." -> {"a", "person's", "arm", "raised"}).
std::vector<std::string> split_words(const std::string& text);

class Vocabulary {
 public:
  Vocabulary() = default;
  /// @brief Every lemma seen at least `min_count` times in the captions' tokens (the caption's
  /// own words where it has no tokens), sorted, then the adjacent pairs seen at least
  /// max(2, min_count) times ("a+b"), sorted, and the written-form -> lemma table.
  static Vocabulary build(const std::vector<corpus::Caption>& captions, int min_count = 1);

  std::size_t size() const { return words_.size(); }
  /// @brief Inverse document frequencies of the entries, log((1 + N) / (1 + df)) + 1 over the N
  /// training captions (scikit-learn's smooth idf): the weights of the text encoder's pooling, so
  /// that "squat" counts for more than "a" or "person". Empty for a vocabulary read without them.
  const std::vector<double>& idf() const { return idf_; }
  /// @brief Sets the weights (one per entry, > 0). @throws h3d::Error otherwise.
  void set_idf(std::vector<double> idf);
  const std::vector<std::string>& words() const { return words_; }
  /// @brief The id of a lemma, or -1.
  int id(const std::string& lemma) const;
  /// @brief The lemma a written word stands for: the learned table, else suffix rules that reach
  /// a known lemma ("kicks" -> "kick", "waving" -> "wave", "jumped" -> "jump"), else the word.
  std::string lemma(const std::string& word) const;
  /// @brief Ids of lemmas in order: the known lemmas', then the known adjacent pairs'.
  std::vector<int> ids_of_lemmas(const std::vector<std::string>& lemmas) const;
  /// @brief Ids of a caption: of its tokens' lemmas where it has tokens, else of its text's words.
  std::vector<int> ids(const corpus::Caption& c) const;
  /// @brief Ids of a free text (the words' lemmas). Unknown words are skipped; `unknown`, when
  /// given, receives them.
  std::vector<int> ids(const std::string& text, std::vector<std::string>* unknown = nullptr) const;

  /// @brief One string for model files: the lemmas, then the written forms as "form=lemma",
  /// newline-separated, the two parts separated by an empty line.
  std::string serialize() const;
  /// @brief The inverse of serialize(). @throws h3d::Error naming `source` when damaged.
  static Vocabulary deserialize(const std::string& text, const std::string& source);

 private:
  std::vector<std::string> words_;
  std::vector<double> idf_;
  std::unordered_map<std::string, int> index_;
  std::unordered_map<std::string, std::string> forms_;  // written form -> lemma
};

}  // namespace h3d::diffusion
