#include "diffusion/text.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <sstream>

#include "formats/error.hpp"

namespace h3d::diffusion {

std::vector<std::string> split_words(const std::string& text) {
  std::vector<std::string> out;
  std::string w;
  for (char ch : text) {
    const unsigned char c = static_cast<unsigned char>(ch);
    if (std::isalnum(c) || c == '\'' || c >= 0x80) {
      w.push_back(static_cast<char>(std::tolower(c)));
    } else if (!w.empty()) {
      out.push_back(std::move(w));
      w.clear();
    }
  }
  if (!w.empty()) out.push_back(std::move(w));
  return out;
}

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Lemmas of a caption: its tokens' words, or the words of its text where it has none.
std::vector<std::string> caption_lemmas(const corpus::Caption& c) {
  std::vector<std::string> out;
  if (c.tokens.empty()) return split_words(c.text);
  for (const corpus::Token& t : c.tokens) {
    for (std::string& w : split_words(t.word)) out.push_back(std::move(w));
  }
  return out;
}

bool ends_with(const std::string& s, const std::string& suf) {
  return s.size() > suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

}  // namespace

Vocabulary Vocabulary::build(const std::vector<corpus::Caption>& captions, int min_count) {
  std::map<std::string, int> counts, pairs;
  std::map<std::string, std::map<std::string, int>> forms;  // form -> lemma -> count
  for (const corpus::Caption& c : captions) {
    const std::vector<std::string> lemmas = caption_lemmas(c);
    for (const std::string& l : lemmas) ++counts[l];
    for (std::size_t i = 1; i < lemmas.size(); ++i) ++pairs[lemmas[i - 1] + "+" + lemmas[i]];
    if (c.tokens.empty()) continue;
    // The written words align with the tokens where spaCy split the text into words only.
    const std::vector<std::string> written = split_words(c.text);
    std::vector<std::string> token_words;
    for (const corpus::Token& t : c.tokens) token_words.push_back(lower(t.word));
    if (written.size() != token_words.size()) continue;
    for (std::size_t i = 0; i < written.size(); ++i)
      if (written[i] != token_words[i]) ++forms[written[i]][token_words[i]];
  }
  Vocabulary v;
  for (const auto& [w, n] : counts)
    if (n >= min_count) {
      v.index_[w] = static_cast<int>(v.words_.size());
      v.words_.push_back(w);
    }
  // Word pairs seen at least twice ("right+arm", "left+leg"): what a bag of single words cannot
  // tell apart.
  for (const auto& [w, n] : pairs)
    if (n >= std::max(2, min_count)) {
      v.index_[w] = static_cast<int>(v.words_.size());
      v.words_.push_back(w);
    }
  // Document frequencies of the entries (a caption counts once per entry).
  std::vector<double> df(v.words_.size(), 0.0);
  for (const corpus::Caption& c : captions) {
    std::vector<int> ids = v.ids_of_lemmas(caption_lemmas(c));
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    for (int i : ids) df[static_cast<std::size_t>(i)] += 1;
  }
  const double N = static_cast<double>(captions.size());
  v.idf_.resize(df.size());
  for (std::size_t i = 0; i < df.size(); ++i) v.idf_[i] = std::log((1 + N) / (1 + df[i])) + 1;
  for (const auto& [form, lemmas] : forms) {
    const auto best = std::max_element(lemmas.begin(), lemmas.end(), [](const auto& a, const auto& b) {
      return a.second < b.second;
    });
    if (v.index_.count(best->first)) v.forms_[form] = best->first;
  }
  return v;
}

void Vocabulary::set_idf(std::vector<double> idf) {
  if (idf.size() != words_.size())
    throw Error("vocabulary: " + std::to_string(idf.size()) + " weights for " +
                std::to_string(words_.size()) + " entries");
  for (double x : idf)
    if (!(x > 0) || !std::isfinite(x)) throw Error("vocabulary: weights must be finite and > 0");
  idf_ = std::move(idf);
}

int Vocabulary::id(const std::string& lemma) const {
  const auto it = index_.find(lemma);
  return it == index_.end() ? -1 : it->second;
}

std::string Vocabulary::lemma(const std::string& word) const {
  if (index_.count(word)) return word;
  const auto it = forms_.find(word);
  if (it != forms_.end()) return it->second;
  // Suffix rules, tried in order; the first that reaches a known lemma wins.
  struct Rule {
    const char* suffix;
    const char* replace;
  };
  static const Rule rules[] = {
      {"ies", "y"}, {"ied", "y"}, {"es", ""}, {"s", ""},  {"ing", ""}, {"ing", "e"},
      {"ed", ""},   {"ed", "e"},  {"d", ""},  {"ly", ""}, {"er", ""},  {"est", ""},
  };
  for (const Rule& r : rules) {
    if (!ends_with(word, r.suffix)) continue;
    std::string stem = word.substr(0, word.size() - std::string(r.suffix).size());
    std::string cand = stem + r.replace;
    if (index_.count(cand)) return cand;
    // Doubled consonants: "stepping" -> "step", "hopped" -> "hop".
    if (std::string(r.replace).empty() && stem.size() >= 3 &&
        stem[stem.size() - 1] == stem[stem.size() - 2]) {
      cand = stem.substr(0, stem.size() - 1);
      if (index_.count(cand)) return cand;
    }
  }
  return word;
}

std::vector<int> Vocabulary::ids_of_lemmas(const std::vector<std::string>& lemmas) const {
  std::vector<int> out;
  for (const std::string& l : lemmas) {
    const int i = id(l);
    if (i >= 0) out.push_back(i);
  }
  for (std::size_t k = 1; k < lemmas.size(); ++k) {
    const int i = id(lemmas[k - 1] + "+" + lemmas[k]);
    if (i >= 0) out.push_back(i);
  }
  return out;
}

std::vector<int> Vocabulary::ids(const corpus::Caption& c) const {
  std::vector<std::string> lemmas = caption_lemmas(c);
  if (c.tokens.empty())
    for (std::string& l : lemmas) l = lemma(l);
  return ids_of_lemmas(lemmas);
}

std::vector<int> Vocabulary::ids(const std::string& text, std::vector<std::string>* unknown) const {
  std::vector<std::string> lemmas;
  for (const std::string& w : split_words(text)) {
    lemmas.push_back(lemma(w));
    if (unknown && id(lemmas.back()) < 0) unknown->push_back(w);
  }
  return ids_of_lemmas(lemmas);
}

std::string Vocabulary::serialize() const {
  std::string s;
  for (const std::string& w : words_) s += w + "\n";
  s += "\n";
  std::map<std::string, std::string> sorted(forms_.begin(), forms_.end());
  for (const auto& [f, l] : sorted) s += f + "=" + l + "\n";
  return s;
}

Vocabulary Vocabulary::deserialize(const std::string& text, const std::string& source) {
  Vocabulary v;
  std::istringstream in(text);
  std::string line;
  bool forms = false;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!forms && line.empty()) {
      forms = true;
      continue;
    }
    if (!forms) {
      if (line.find_first_of(" =\t") != std::string::npos || v.index_.count(line) || line.empty())
        throw Error(source, "vocabulary line " + std::to_string(n) + " is not a single new word");
      v.index_[line] = static_cast<int>(v.words_.size());
      v.words_.push_back(line);
    } else {
      const auto eq = line.find('=');
      if (eq == std::string::npos || eq == 0 || !v.index_.count(line.substr(eq + 1)))
        throw Error(source, "vocabulary line " + std::to_string(n) +
                                " is not 'form=lemma' with a known lemma");
      v.forms_[line.substr(0, eq)] = line.substr(eq + 1);
    }
  }
  if (!forms) throw Error(source, "vocabulary is truncated (no end of the word list)");
  return v;
}

}  // namespace h3d::diffusion
