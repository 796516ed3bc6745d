#include "formats/pickle.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>
#include <unordered_map>

#include "formats/error.hpp"
#include "formats/files.hpp"

// The reader is a stack machine over the bytes (no recursion anywhere that the input can drive).
// Objects are built in an arena of mutable nodes (Obj, raw pointers between them, owned by the
// arena, so that a self-containing structure can neither leak nor be freed recursively); at STOP
// the graph is checked (cycles, nesting, expansion) and frozen into shared, immutable Values with
// an explicit-stack depth-first walk that keeps the sharing of the memo.

namespace h3d::pickle {
namespace {

constexpr std::size_t kMaxNesting = 256;  // open MARKs, container depth, tuple keys
constexpr std::size_t kMaxRank = 32;      // numpy's NPY_MAXDIMS
constexpr int kMaxProtocol = 5;

const char kWhatIsRead[] = "only numpy arrays, numbers, strings, lists, tuples and dicts are read";

// Problems may quote input bytes: shown as printable ASCII (as npy.cpp does).
std::string printable(std::string s) {
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
  return s;
}

std::string hex2(unsigned v) {
  const char* d = "0123456789abcdef";
  return std::string("0x") + d[(v >> 4) & 15] + d[v & 15];
}

enum class Global {
  kReconstruct,  // numpy.core.multiarray._reconstruct
  kNdarray,      // numpy.ndarray
  kDType,        // numpy.dtype
  kScalar,       // numpy.core.multiarray.scalar
  kFromBuffer,   // numpy.core.numeric._frombuffer (protocol 5)
  kEncode,       // _codecs.encode (protocol 0-2 bytes)
  kBytes,        // builtins.bytes (protocol 0-2 empty bytes)
  kOrderedDict,  // collections.OrderedDict
};

struct AllowedGlobal {
  const char* module;
  const char* name;
  Global g;
};

constexpr AllowedGlobal kAllowed[] = {
    {"numpy.core.multiarray", "_reconstruct", Global::kReconstruct},
    {"numpy._core.multiarray", "_reconstruct", Global::kReconstruct},
    {"numpy", "ndarray", Global::kNdarray},
    {"numpy", "dtype", Global::kDType},
    {"numpy.core.multiarray", "scalar", Global::kScalar},
    {"numpy._core.multiarray", "scalar", Global::kScalar},
    {"numpy.core.numeric", "_frombuffer", Global::kFromBuffer},
    {"numpy._core.numeric", "_frombuffer", Global::kFromBuffer},
    {"_codecs", "encode", Global::kEncode},
    {"builtins", "bytes", Global::kBytes},
    {"__builtin__", "bytes", Global::kBytes},
    {"collections", "OrderedDict", Global::kOrderedDict},
};

// A numpy dtype object while it is being rebuilt (REDUCE, then BUILD sets the byte order).
struct DTypeObj {
  bool is_object = false;
  npy::DType dt;
  std::string text;  // as written, e.g. "f4"
};

struct Obj;

struct ArrayObj {
  NdArray nd;              // everything but `objects`
  std::vector<Obj*> objs;  // object arrays' elements, C order
  bool built = false;      // BUILD (or _frombuffer) gave it its data
};

struct Obj {
  enum class K : std::uint8_t {
    kNone,
    kBool,
    kInt,
    kFloat,
    kStr,
    kBytes,
    kList,
    kTuple,
    kDict,
    kArray,
    kGlobal,
    kDType
  };
  K k = K::kNone;
  std::uint8_t color = 0;  // freeze walk: 0 unseen, 1 on the walk's stack, 2 done
  bool b = false;
  Global g = Global::kNdarray;
  std::int64_t i = 0;
  double f = 0;
  std::size_t off = 0;                      // byte offset of the opcode that made it (for messages)
  std::string s;                            // kStr (UTF-8), kBytes, kGlobal's "module.name"
  std::vector<Obj*> items;                  // kList, kTuple
  std::vector<std::pair<Obj*, Obj*>> dict;  // kDict, insertion order
  std::unique_ptr<std::unordered_map<std::string, std::size_t>> index;  // kDict: key -> slot
  std::unique_ptr<ArrayObj> arr;                                        // kArray
  std::unique_ptr<DTypeObj> dtype;                                      // kDType
  ValuePtr frozen;                                                      // after freezing
  std::uint64_t cost = 0;  // expanded size, after freezing
};

const char* kind_name(Obj::K k) {
  switch (k) {
    case Obj::K::kNone:
      return "None";
    case Obj::K::kBool:
      return "bool";
    case Obj::K::kInt:
      return "int";
    case Obj::K::kFloat:
      return "float";
    case Obj::K::kStr:
      return "str";
    case Obj::K::kBytes:
      return "bytes";
    case Obj::K::kList:
      return "list";
    case Obj::K::kTuple:
      return "tuple";
    case Obj::K::kDict:
      return "dict";
    case Obj::K::kArray:
      return "ndarray";
    case Obj::K::kGlobal:
      return "global";
    case Obj::K::kDType:
      return "numpy.dtype";
  }
  return "?";
}

std::string describe(const Obj* o) {
  if (o->k == Obj::K::kGlobal) return "the global " + o->s;
  return std::string("a ") + kind_name(o->k);
}

const char* opname(unsigned op) {
  switch (op) {
    case '(':
      return "MARK";
    case '.':
      return "STOP";
    case '0':
      return "POP";
    case '1':
      return "POP_MARK";
    case '2':
      return "DUP";
    case 'F':
      return "FLOAT";
    case 'I':
      return "INT";
    case 'J':
      return "BININT";
    case 'K':
      return "BININT1";
    case 'L':
      return "LONG";
    case 'M':
      return "BININT2";
    case 'N':
      return "NONE";
    case 'P':
      return "PERSID";
    case 'Q':
      return "BINPERSID";
    case 'R':
      return "REDUCE";
    case 'S':
      return "STRING";
    case 'T':
      return "BINSTRING";
    case 'U':
      return "SHORT_BINSTRING";
    case 'V':
      return "UNICODE";
    case 'X':
      return "BINUNICODE";
    case 'a':
      return "APPEND";
    case 'b':
      return "BUILD";
    case 'c':
      return "GLOBAL";
    case 'd':
      return "DICT";
    case '}':
      return "EMPTY_DICT";
    case 'e':
      return "APPENDS";
    case 'g':
      return "GET";
    case 'h':
      return "BINGET";
    case 'i':
      return "INST";
    case 'j':
      return "LONG_BINGET";
    case 'l':
      return "LIST";
    case ']':
      return "EMPTY_LIST";
    case 'o':
      return "OBJ";
    case 'p':
      return "PUT";
    case 'q':
      return "BINPUT";
    case 'r':
      return "LONG_BINPUT";
    case 's':
      return "SETITEM";
    case 't':
      return "TUPLE";
    case ')':
      return "EMPTY_TUPLE";
    case 'u':
      return "SETITEMS";
    case 'G':
      return "BINFLOAT";
    case 'B':
      return "BINBYTES";
    case 'C':
      return "SHORT_BINBYTES";
    case 0x80:
      return "PROTO";
    case 0x81:
      return "NEWOBJ";
    case 0x82:
      return "EXT1";
    case 0x83:
      return "EXT2";
    case 0x84:
      return "EXT4";
    case 0x85:
      return "TUPLE1";
    case 0x86:
      return "TUPLE2";
    case 0x87:
      return "TUPLE3";
    case 0x88:
      return "NEWTRUE";
    case 0x89:
      return "NEWFALSE";
    case 0x8a:
      return "LONG1";
    case 0x8b:
      return "LONG4";
    case 0x8c:
      return "SHORT_BINUNICODE";
    case 0x8d:
      return "BINUNICODE8";
    case 0x8e:
      return "BINBYTES8";
    case 0x8f:
      return "EMPTY_SET";
    case 0x90:
      return "ADDITEMS";
    case 0x91:
      return "FROZENSET";
    case 0x92:
      return "NEWOBJ_EX";
    case 0x93:
      return "STACK_GLOBAL";
    case 0x94:
      return "MEMOIZE";
    case 0x95:
      return "FRAME";
    case 0x96:
      return "BYTEARRAY8";
    case 0x97:
      return "NEXT_BUFFER";
    case 0x98:
      return "READONLY_BUFFER";
    default:
      return nullptr;
  }
}

void append_utf8(std::string& out, std::uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

// Decodes one code point of UTF-8 at s[i]; false when malformed (overlong, surrogate, > U+10FFFF).
bool next_utf8(const std::string& s, std::size_t& i, std::uint32_t& cp) {
  const auto u = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned c = u(i);
  std::size_t n;
  std::uint32_t min;
  if (c < 0x80) {
    cp = c, ++i;
    return true;
  } else if ((c & 0xE0) == 0xC0) {
    n = 1, cp = c & 0x1F, min = 0x80;
  } else if ((c & 0xF0) == 0xE0) {
    n = 2, cp = c & 0x0F, min = 0x800;
  } else if ((c & 0xF8) == 0xF0) {
    n = 3, cp = c & 0x07, min = 0x10000;
  } else {
    return false;
  }
  if (n > s.size() - i - 1) return false;
  for (std::size_t k = 1; k <= n; ++k) {
    if ((u(i + k) & 0xC0) != 0x80) return false;
    cp = (cp << 6) | (u(i + k) & 0x3F);
  }
  if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
  i += n + 1;
  return true;
}

bool valid_utf8(const std::string& s) {
  std::uint32_t cp;
  for (std::size_t i = 0; i < s.size();)
    if (!next_utf8(s, i, cp)) return false;
  return true;
}

// str (UTF-8) -> latin-1 bytes; false when a code point is above U+00FF.
bool utf8_to_latin1(const std::string& s, std::string& out) {
  out.clear();
  std::uint32_t cp;
  for (std::size_t i = 0; i < s.size();) {
    if (!next_utf8(s, i, cp) || cp > 0xFF) return false;
    out += static_cast<char>(cp);
  }
  return true;
}

std::uint64_t load_uint(const char* p, int n, bool big_endian) {
  std::uint64_t v = 0;
  for (int k = 0; k < n; ++k) {
    const int idx = big_endian ? k : n - 1 - k;
    v = (v << 8) | static_cast<unsigned char>(p[idx]);
  }
  return v;
}

// One element of a numeric dtype as a double, as npy's reader converts it.
double element(const npy::DType& dt, const char* p) {
  double v = 0;
  npy::convert_elements<double>(dt, p, 1, &v, "");
  return v;
}

class Parser {
 public:
  Parser(const char* bytes, std::size_t size, const std::string& name, std::size_t base)
      : p_(bytes), n_(size), name_(name), base_(base) {
    // Generous for real files (arrays cost their size/1024, strings theirs), tiny against a bomb.
    budget_ = 8 * static_cast<std::uint64_t>(size) + 65536;
    copy_budget_ = 8 * static_cast<std::uint64_t>(size) + (std::uint64_t{1} << 20);
  }

  ValuePtr run(std::size_t* consumed);

 private:
  // --- Messages.
  [[noreturn]] void fail_at(std::size_t off, const std::string& problem,
                            const std::string& tail = "") const {
    throw Error(name_,
                printable(problem + " at byte offset " + std::to_string(base_ + off) + tail));
  }
  [[noreturn]] void fail(const std::string& problem) const { fail_at(op_pos_, problem); }
  std::string op() const {
    const char* n = opname(op_);
    return n ? n : hex2(op_);
  }

  // --- Input.
  void need(std::uint64_t k) const {
    if (k > n_ - pos_)
      fail("truncated: " + op() + " needs " + std::to_string(k) + " more bytes, the pickle has " +
           std::to_string(n_ - pos_));
  }
  const char* take(std::uint64_t k) {
    need(k);
    const char* q = p_ + pos_;
    pos_ += static_cast<std::size_t>(k);
    return q;
  }
  std::uint64_t take_uint(int k) {
    return load_uint(take(static_cast<std::uint64_t>(k)), k, false);
  }
  std::string line() {
    const void* nl = std::memchr(p_ + pos_, '\n', n_ - pos_);
    if (!nl) fail("truncated: " + op() + " has no end of line");
    const std::size_t len = static_cast<std::size_t>(static_cast<const char*>(nl) - (p_ + pos_));
    std::string s(p_ + pos_, len);
    pos_ += len + 1;
    return s;
  }
  std::int64_t decimal(std::string s, bool allow_l) {
    if (allow_l && !s.empty() && s.back() == 'L') s.pop_back();
    std::int64_t v = 0;
    const char* b = s.data();
    const char* e = s.data() + s.size();
    if (b != e && *b == '+') ++b;
    const auto r = std::from_chars(b, e, v);
    if (r.ec == std::errc::result_out_of_range)
      fail("int beyond 64 bits (" + op() + " " + s.substr(0, 40) + ")");
    if (r.ec != std::errc() || r.ptr != e || b == e)
      fail(op() + " is not an integer: '" + s.substr(0, 40) + "'");
    return v;
  }

  // Bytes copied from objects already read (a shared bytes object rebuilt into many arrays, a big
  // key hashed into many dicts): bounded, so that no small file costs quadratic time or memory.
  void charge(std::uint64_t bytes) {
    copied_ += bytes;
    if (copied_ > copy_budget_)
      fail("the pickle copies more than " + std::to_string(copy_budget_) +
           " bytes through shared references (" + op() + ")");
  }

  // --- Objects.
  Obj* make(Obj::K k) {
    if (arena_.size() >= 4 * static_cast<std::uint64_t>(n_) + 1024)  // cannot happen: each opcode
      fail("too many objects for the pickle's size");                // makes at most one
    arena_.emplace_back();
    Obj* o = &arena_.back();
    o->k = k;
    o->off = op_pos_;
    return o;
  }
  Obj* make_int(std::int64_t v) {
    Obj* o = make(Obj::K::kInt);
    o->i = v;
    return o;
  }
  Obj* make_str(std::string s, bool utf8) {
    if (utf8 && !valid_utf8(s)) fail(op() + " holds text that is not valid UTF-8");
    Obj* o = make(Obj::K::kStr);
    o->s = std::move(s);
    return o;
  }
  Obj* make_bytes(std::string s) {
    Obj* o = make(Obj::K::kBytes);
    o->s = std::move(s);
    return o;
  }
  // Python 2 str (STRING opcodes): text when ASCII, bytes otherwise.
  Obj* make_py2_str(std::string s) {
    const bool ascii = std::all_of(s.begin(), s.end(), [](char c) { return (c & 0x80) == 0; });
    return ascii ? make_str(std::move(s), false) : make_bytes(std::move(s));
  }

  // --- Stack.
  std::size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  void push(Obj* o) { stack_.push_back(o); }
  Obj* pop() {
    if (stack_.size() <= floor()) fail("stack underflow: " + op() + " needs a value");
    Obj* o = stack_.back();
    stack_.pop_back();
    return o;
  }
  Obj* top() const {
    if (stack_.size() <= floor()) fail("stack underflow: " + op() + " needs a value");
    return stack_.back();
  }
  std::vector<Obj*> pop_mark() {
    if (marks_.empty()) fail(op() + " without a MARK before it");
    const std::size_t k = marks_.back();
    marks_.pop_back();
    std::vector<Obj*> items(stack_.begin() + static_cast<std::ptrdiff_t>(k), stack_.end());
    stack_.resize(k);
    return items;
  }

  // --- Memo.
  void put(std::uint64_t id) { memo_[id] = top(); }
  void get(std::uint64_t id) {
    const auto it = memo_.find(id);
    if (it == memo_.end())
      fail("memo id " + std::to_string(id) + " was never stored (" + op() + ")");
    push(it->second);
  }

  // --- Dicts: keys are compared as Python does (1 == 1.0 == True) through a canonical encoding.
  std::string key_of(const Obj* k);
  void set_item(Obj* d, Obj* k, Obj* v) {
    if (d->k != Obj::K::kDict) fail(op() + " into " + describe(d) + ", not a dict");
    std::string key = key_of(k);
    if (!d->index) d->index = std::make_unique<std::unordered_map<std::string, std::size_t>>();
    const auto [it, fresh] = d->index->emplace(std::move(key), d->dict.size());
    if (fresh)
      d->dict.emplace_back(k, v);
    else
      d->dict[it->second].second = v;
  }
  void append(Obj* l, Obj* v) {
    if (l->k != Obj::K::kList) fail(op() + " to " + describe(l) + ", not a list");
    l->items.push_back(v);
  }

  // --- The numpy callables.
  Obj* resolve_global(const std::string& module, const std::string& name);
  Obj* reduce(Obj* callable, Obj* args);
  void build(Obj* o, Obj* state);
  DTypeObj parse_dtype(const std::string& text) const;
  const DTypeObj& dtype_arg(const Obj* o, const char* what) const {
    if (o->k != Obj::K::kDType)
      fail(std::string(what) + " must be a numpy dtype, not " + describe(o));
    return *o->dtype;
  }
  std::vector<std::size_t> shape_arg(const Obj* o, const char* what) const;
  std::string bytes_arg(const Obj* o, const char* what);
  std::size_t data_size(const std::vector<std::size_t>& shape, const npy::DType& dt) const;

  ValuePtr freeze(Obj* root);
  void finish(Obj* o);

  const char* p_;
  std::size_t n_;
  const std::string& name_;
  std::size_t base_;
  std::size_t pos_ = 0, op_pos_ = 0;
  unsigned op_ = 0;
  std::uint64_t budget_;
  std::uint64_t copy_budget_, copied_ = 0;
  std::deque<Obj> arena_;
  std::vector<Obj*> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint64_t, Obj*> memo_;
};

std::string Parser::key_of(const Obj* root) {
  std::string out;
  std::vector<const Obj*> work{root};  // nullptr closes a tuple
  std::size_t depth = 0;
  const std::uint64_t limit = std::min<std::uint64_t>(4 * static_cast<std::uint64_t>(n_) + 4096,
                                                      copy_budget_ - copied_ + 1);
  while (!work.empty()) {
    const Obj* o = work.back();
    work.pop_back();
    if (!o) {
      out += ')';
      --depth;
      continue;
    }
    switch (o->k) {
      case Obj::K::kNone:
        out += 'N';
        break;
      case Obj::K::kBool:
      case Obj::K::kInt:
        out += 'n' + std::to_string(o->k == Obj::K::kBool ? (o->b ? 1 : 0) : o->i) + ';';
        break;
      case Obj::K::kFloat:
        if (std::isfinite(o->f) && o->f == std::floor(o->f) && std::fabs(o->f) < 9.2e18) {
          out += 'n' + std::to_string(static_cast<std::int64_t>(o->f)) + ';';  // 1.0 == 1
        } else {
          char b[8];
          std::memcpy(b, &o->f, 8);
          out += 'f';
          out.append(b, 8);
        }
        break;
      case Obj::K::kStr:
      case Obj::K::kBytes:
        out += (o->k == Obj::K::kStr ? 's' : 'b') + std::to_string(o->s.size()) + ':';
        out += o->s;
        break;
      case Obj::K::kTuple:
        if (++depth > kMaxNesting) fail("dict key: tuples nested deeper than 256");
        out += '(';
        work.push_back(nullptr);
        for (auto it = o->items.rbegin(); it != o->items.rend(); ++it) work.push_back(*it);
        break;
      default:
        fail(std::string("unhashable dict key: ") + describe(o) + " cannot be a key (" + op() +
             ")");
    }
    if (out.size() > limit) {
      if (copied_ + out.size() > copy_budget_) charge(out.size());
      fail("dict key expands to more than the pickle's size (shared tuples)");
    }
  }
  charge(out.size());
  return out;
}

Obj* Parser::resolve_global(const std::string& module, const std::string& name) {
  for (const AllowedGlobal& a : kAllowed) {
    if (module == a.module && name == a.name) {
      Obj* o = make(Obj::K::kGlobal);
      o->g = a.g;
      o->s = module + "." + name;
      return o;
    }
  }
  fail_at(op_pos_, "refused global " + module.substr(0, 200) + "." + name.substr(0, 200),
          std::string(": ") + kWhatIsRead);
}

DTypeObj Parser::parse_dtype(const std::string& text) const {
  DTypeObj d;
  d.text = text;
  std::size_t k = 0;
  if (!text.empty() && (text[0] == '<' || text[0] == '>' || text[0] == '|' || text[0] == '=')) {
    d.dt.big_endian = text[0] == '>';
    k = 1;
  }
  const std::string body = text.substr(k);
  const std::string q = "'" + text.substr(0, 40) + "'";
  const std::string only = ": only float, int, uint, bool and object arrays are read";
  if (body.empty()) fail("unsupported numpy dtype ''");
  const char c = body[0];
  const std::string digits = body.substr(1);
  int size = 0;
  if (!digits.empty() && digits.size() <= 2 &&
      std::all_of(digits.begin(), digits.end(), [](char ch) { return ch >= '0' && ch <= '9'; }))
    size = std::stoi(digits);
  if (body == "bool" || body == "?" || body == "b1") {
    d.dt.kind = npy::Kind::kBool, d.dt.size = 1;
    return d;
  }
  switch (c) {
    case 'O':
      if (!(digits.empty() || size == 4 || size == 8)) break;
      d.is_object = true;
      d.dt.size = 8;
      return d;
    case 'f':
      if (size != 2 && size != 4 && size != 8) break;
      d.dt.kind = npy::Kind::kFloat, d.dt.size = size;
      return d;
    case 'i':
    case 'u':
      if (size != 1 && size != 2 && size != 4 && size != 8) break;
      d.dt.kind = c == 'i' ? npy::Kind::kInt : npy::Kind::kUInt, d.dt.size = size;
      return d;
    case 'c':
      fail("unsupported numpy dtype " + q + " (complex numbers)" + only);
    case 'U':
    case 'S':
    case 'a':
      fail("unsupported numpy dtype " + q + " (strings)" + only);
    case 'V':
      fail("unsupported numpy dtype " + q + " (structured or void)" + only);
    case 'M':
    case 'm':
      fail("unsupported numpy dtype " + q + " (dates or times)" + only);
    default:
      break;
  }
  fail("unsupported numpy dtype " + q + only);
}

std::vector<std::size_t> Parser::shape_arg(const Obj* o, const char* what) const {
  if (o->k != Obj::K::kTuple) fail(std::string(what) + " must be a tuple, not " + describe(o));
  if (o->items.size() > kMaxRank)
    fail(std::string(what) + " has more than " + std::to_string(kMaxRank) + " dimensions");
  std::vector<std::size_t> shape;
  for (const Obj* d : o->items) {
    if (d->k != Obj::K::kInt || d->i < 0) fail(std::string(what) + " must hold non-negative ints");
    shape.push_back(static_cast<std::size_t>(d->i));
  }
  return shape;
}

std::string Parser::bytes_arg(const Obj* o, const char* what) {
  charge(o->s.size());
  if (o->k == Obj::K::kBytes) return o->s;
  std::string out;
  if (o->k == Obj::K::kStr && utf8_to_latin1(o->s, out)) return out;  // Python 2 era raw data
  fail(std::string(what) + " must be bytes, not " + describe(o));
}

std::size_t Parser::data_size(const std::vector<std::size_t>& shape, const npy::DType& dt) const {
  std::size_t count = 1;
  for (std::size_t d : shape) {
    if (d != 0 && count > std::numeric_limits<std::size_t>::max() / d / 8)
      fail("array shape " + npy::shape_str(shape) + " is too large to be real");
    count *= d;
  }
  return count * static_cast<std::size_t>(dt.size);
}

Obj* Parser::reduce(Obj* callable, Obj* args) {
  if (callable->k != Obj::K::kGlobal)
    fail(op() + " calls " + describe(callable) + ", which is not a callable read here");
  if (args->k != Obj::K::kTuple)
    fail(op() + " arguments of " + callable->s + " are " + describe(args) + ", not a tuple");
  const std::vector<Obj*>& a = args->items;
  const std::string who = callable->s;
  const auto arity = [&](std::size_t lo, std::size_t hi) {
    if (a.size() < lo || a.size() > hi)
      fail(who + " called with " + std::to_string(a.size()) + " arguments (" + op() + ")");
  };
  switch (callable->g) {
    case Global::kReconstruct: {
      arity(3, 3);
      if (a[0]->k != Obj::K::kGlobal || a[0]->g != Global::kNdarray)
        fail(who + "'s subtype must be numpy.ndarray, not " + describe(a[0]));
      shape_arg(a[1], "_reconstruct's shape");
      if (a[2]->k != Obj::K::kBytes && a[2]->k != Obj::K::kStr)
        fail(who + "'s type code must be bytes, not " + describe(a[2]));
      Obj* o = make(Obj::K::kArray);
      o->arr = std::make_unique<ArrayObj>();
      return o;
    }
    case Global::kDType: {
      arity(1, 3);
      if (a[0]->k != Obj::K::kStr) fail("numpy.dtype of " + describe(a[0]) + ", not a str");
      if (a[0]->s.size() > 16) fail("unsupported numpy dtype '" + a[0]->s.substr(0, 40) + "...'");
      for (std::size_t k = 1; k < a.size(); ++k)
        if (a[k]->k != Obj::K::kBool && a[k]->k != Obj::K::kInt)
          fail("numpy.dtype's flags must be bools, not " + describe(a[k]));
      Obj* o = make(Obj::K::kDType);
      o->dtype = std::make_unique<DTypeObj>(parse_dtype(a[0]->s));
      return o;
    }
    case Global::kScalar: {
      arity(2, 2);
      const DTypeObj& d = dtype_arg(a[0], "numpy scalar's dtype");
      if (d.is_object) fail("numpy object scalars are not read");
      const std::string raw = bytes_arg(a[1], "numpy scalar's data");
      if (raw.size() != static_cast<std::size_t>(d.dt.size))
        fail("numpy " + d.dt.name() + " scalar has " + std::to_string(raw.size()) +
             " bytes of data, not " + std::to_string(d.dt.size));
      const std::uint64_t u = load_uint(raw.data(), d.dt.size, d.dt.big_endian && d.dt.size > 1);
      switch (d.dt.kind) {
        case npy::Kind::kBool: {
          Obj* o = make(Obj::K::kBool);
          o->b = u != 0;
          return o;
        }
        case npy::Kind::kFloat: {
          Obj* o = make(Obj::K::kFloat);
          o->f = element(d.dt, raw.data());
          return o;
        }
        case npy::Kind::kInt: {
          const int shift = 64 - 8 * d.dt.size;
          return make_int(static_cast<std::int64_t>(u << shift) >> shift);
        }
        case npy::Kind::kUInt:
          if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
            fail("numpy uint64 scalar " + std::to_string(u) + " is beyond the int64 range");
          return make_int(static_cast<std::int64_t>(u));
      }
      fail("bad numpy scalar");
    }
    case Global::kFromBuffer: {
      arity(4, 4);
      const std::string raw = bytes_arg(a[0], "_frombuffer's buffer");
      const DTypeObj& d = dtype_arg(a[1], "_frombuffer's dtype");
      if (d.is_object) fail("_frombuffer of dtype object is not read");
      std::vector<std::size_t> shape = shape_arg(a[2], "_frombuffer's shape");
      if (a[3]->k != Obj::K::kStr || (a[3]->s != "C" && a[3]->s != "F"))
        fail("_frombuffer's order must be 'C' or 'F'");
      const std::size_t need = data_size(shape, d.dt);
      if (need != raw.size())
        fail("array data is " + std::to_string(raw.size()) + " bytes, but shape " +
             npy::shape_str(shape) + " " + d.dt.name() + " needs " + std::to_string(need));
      Obj* o = make(Obj::K::kArray);
      o->arr = std::make_unique<ArrayObj>();
      o->arr->nd.shape = std::move(shape);
      o->arr->nd.dtype = d.dt;
      o->arr->nd.fortran_order = a[3]->s == "F";
      o->arr->nd.raw = raw;
      o->arr->built = true;
      return o;
    }
    case Global::kEncode: {
      arity(2, 2);
      if (a[0]->k != Obj::K::kStr || a[1]->k != Obj::K::kStr)
        fail("_codecs.encode's arguments must be str");
      const std::string& enc = a[1]->s;
      if (enc != "latin1" && enc != "latin-1" && enc != "latin_1" && enc != "iso-8859-1" &&
          enc != "iso8859-1")
        fail("_codecs.encode with encoding '" + enc.substr(0, 40) + "': only latin1 is read");
      std::string out;
      if (!utf8_to_latin1(a[0]->s, out)) fail("_codecs.encode of text beyond latin-1");
      return make_bytes(std::move(out));
    }
    case Global::kBytes:
      if (!a.empty()) fail(who + " with arguments is not read (only the empty bytes)");
      return make_bytes("");
    case Global::kOrderedDict:
      if (!a.empty()) fail(who + " with arguments is not read");
      return make(Obj::K::kDict);
    case Global::kNdarray:
      break;
  }
  fail("numpy.ndarray is only read as the subtype argument of _reconstruct (" + op() + ")");
}

void Parser::build(Obj* o, Obj* state) {
  if (o->k == Obj::K::kDType) {
    // (version, byteorder, subarray, names, fields, elsize, alignment, flags[, metadata])
    if (state->k != Obj::K::kTuple || state->items.size() < 5 || state->items.size() > 9)
      fail("numpy dtype state is " + describe(state) + ", not a tuple of 5 to 9 items");
    const std::vector<Obj*>& s = state->items;
    if (s[0]->k != Obj::K::kInt) fail("numpy dtype state has no version");
    if (s[1]->k != Obj::K::kStr || s[1]->s.size() != 1 ||
        std::string("<>|=").find(s[1]->s[0]) == std::string::npos)
      fail("numpy dtype state has no byte order ('<', '>', '|' or '=')");
    if (s[2]->k != Obj::K::kNone)
      fail("unsupported numpy dtype '" + o->dtype->text + "' with a subarray");
    if (s.size() >= 7 && (s[3]->k != Obj::K::kNone || s[4]->k != Obj::K::kNone))
      fail("unsupported numpy dtype: a structured dtype (record fields)");
    o->dtype->dt.big_endian = s[1]->s[0] == '>';
    return;
  }
  if (o->k != Obj::K::kArray) fail(op() + " on " + describe(o) + " is not read");
  ArrayObj& a = *o->arr;
  if (a.built) fail(op() + " on an ndarray that already has its data");
  // (version, shape, dtype, is_fortran, rawdata) or without the version.
  if (state->k != Obj::K::kTuple || (state->items.size() != 5 && state->items.size() != 4))
    fail("ndarray state is " + describe(state) + ", not a tuple of 5 items");
  const std::size_t k = state->items.size() == 5 ? 1 : 0;
  const std::vector<Obj*>& s = state->items;
  if (k && s[0]->k != Obj::K::kInt) fail("ndarray state has no version");
  a.nd.shape = shape_arg(s[k], "ndarray shape");
  const DTypeObj& d = dtype_arg(s[k + 1], "ndarray dtype");
  const Obj* fo = s[k + 2];
  if (fo->k == Obj::K::kBool)
    a.nd.fortran_order = fo->b;
  else if (fo->k == Obj::K::kInt && (fo->i == 0 || fo->i == 1))
    a.nd.fortran_order = fo->i == 1;
  else
    fail("ndarray state's Fortran flag is " + describe(fo) + ", not a bool");
  const Obj* raw = s[k + 3];
  if (d.is_object) {
    a.nd.is_object = true;
    const std::size_t count = data_size(a.nd.shape, npy::DType{npy::Kind::kUInt, 1, false});
    if (raw->k != Obj::K::kList) fail("object ndarray data is " + describe(raw) + ", not a list");
    if (raw->items.size() != count)
      fail("object ndarray of shape " + npy::shape_str(a.nd.shape) + " has " +
           std::to_string(raw->items.size()) + " elements, not " + std::to_string(count));
    charge(8 * count);
    a.objs = raw->items;
  } else {
    a.nd.dtype = d.dt;
    a.nd.raw = bytes_arg(raw, "ndarray data");
    const std::size_t need = data_size(a.nd.shape, d.dt);
    if (need != a.nd.raw.size())
      fail("array data is " + std::to_string(a.nd.raw.size()) + " bytes, but shape " +
           npy::shape_str(a.nd.shape) + " " + d.dt.name() + " needs " + std::to_string(need));
  }
  a.built = true;
}

ValuePtr Parser::run(std::size_t* consumed) {
  Obj* none = make(Obj::K::kNone);
  Obj* yes = make(Obj::K::kBool);
  yes->b = true;
  Obj* no = make(Obj::K::kBool);
  for (;;) {
    if (pos_ >= n_) fail_at(pos_, "truncated: the pickle ends before its STOP opcode");
    op_pos_ = pos_;
    op_ = static_cast<unsigned char>(p_[pos_++]);
    switch (op_) {
      // --- Constants and numbers.
      case 'N':
        push(none);
        break;
      case 0x88:
        push(yes);
        break;
      case 0x89:
        push(no);
        break;
      case 'I': {
        const std::string s = line();
        if (s == "01")
          push(yes);
        else if (s == "00")
          push(no);
        else
          push(make_int(decimal(s, false)));
        break;
      }
      case 'L':
        push(make_int(decimal(line(), true)));
        break;
      case 'J': {
        const auto u = static_cast<std::uint32_t>(take_uint(4));
        push(make_int(static_cast<std::int32_t>(u)));
        break;
      }
      case 'K':
        push(make_int(static_cast<std::int64_t>(take_uint(1))));
        break;
      case 'M':
        push(make_int(static_cast<std::int64_t>(take_uint(2))));
        break;
      case 0x8a:
      case 0x8b: {
        std::uint64_t len;
        if (op_ == 0x8a) {
          len = take_uint(1);
        } else {
          const auto l = static_cast<std::int32_t>(static_cast<std::uint32_t>(take_uint(4)));
          if (l < 0) fail(op() + " has a negative length");
          len = static_cast<std::uint64_t>(l);
        }
        need(len);
        if (len > 8) fail("int beyond 64 bits (" + op() + " of " + std::to_string(len) + " bytes)");
        std::uint64_t u = take_uint(static_cast<int>(len));
        if (len > 0 && len < 8 && (u >> (8 * len - 1)) & 1) u |= ~std::uint64_t{0} << (8 * len);
        push(make_int(static_cast<std::int64_t>(u)));
        break;
      }
      case 'F': {
        const std::string s = line();
        double v = 0;
        const char* b = s.data();
        const char* e = s.data() + s.size();
        if (b != e && *b == '+') ++b;
        const auto r = std::from_chars(b, e, v);
        if (r.ec != std::errc() || r.ptr != e)
          fail("FLOAT is not a number: '" + s.substr(0, 40) + "'");
        Obj* o = make(Obj::K::kFloat);
        o->f = v;
        push(o);
        break;
      }
      case 'G': {
        const std::uint64_t u = load_uint(take(8), 8, true);
        Obj* o = make(Obj::K::kFloat);
        std::memcpy(&o->f, &u, 8);
        push(o);
        break;
      }
      // --- Text and bytes.
      case 'S': {
        const std::string s = line();
        if (s.size() < 2 || (s[0] != '\'' && s[0] != '"') || s.back() != s[0])
          fail("STRING is not quoted");
        std::string out;
        for (std::size_t k = 1; k + 1 < s.size(); ++k) {
          if (s[k] != '\\') {
            out += s[k];
            continue;
          }
          if (++k + 1 >= s.size()) fail("STRING ends inside an escape");
          const char c = s[k];
          const auto hexval = [](char h) {
            return h >= '0' && h <= '9'   ? h - '0'
                   : h >= 'a' && h <= 'f' ? h - 'a' + 10
                   : h >= 'A' && h <= 'F' ? h - 'A' + 10
                                          : -1;
          };
          switch (c) {
            case 'n':
              out += '\n';
              break;
            case 't':
              out += '\t';
              break;
            case 'r':
              out += '\r';
              break;
            case 'a':
              out += '\a';
              break;
            case 'b':
              out += '\b';
              break;
            case 'f':
              out += '\f';
              break;
            case 'v':
              out += '\v';
              break;
            case '\\':
            case '\'':
            case '"':
              out += c;
              break;
            case 'x': {
              if (k + 3 >= s.size() + 0 || hexval(s[k + 1]) < 0 || hexval(s[k + 2]) < 0)
                fail("STRING has a bad \\x escape");
              out += static_cast<char>(hexval(s[k + 1]) * 16 + hexval(s[k + 2]));
              k += 2;
              break;
            }
            default:
              if (c >= '0' && c <= '7') {
                int v = 0, digits = 0;
                while (digits < 3 && k + 1 < s.size() && s[k] >= '0' && s[k] <= '7') {
                  v = v * 8 + (s[k] - '0');
                  ++k, ++digits;
                }
                --k;
                out += static_cast<char>(v & 0xFF);
              } else {
                out += '\\';
                out += c;
              }
          }
        }
        push(make_py2_str(std::move(out)));
        break;
      }
      case 'T': {
        const auto l = static_cast<std::int32_t>(static_cast<std::uint32_t>(take_uint(4)));
        if (l < 0) fail("BINSTRING has a negative length");
        const char* q = take(static_cast<std::uint64_t>(l));
        push(make_py2_str(std::string(q, static_cast<std::size_t>(l))));
        break;
      }
      case 'U': {
        const std::uint64_t l = take_uint(1);
        const char* q = take(l);
        push(make_py2_str(std::string(q, static_cast<std::size_t>(l))));
        break;
      }
      case 'V': {  // raw-unicode-escape: latin-1 bytes and \uXXXX / \UXXXXXXXX
        const std::string s = line();
        std::string out;
        for (std::size_t k = 0; k < s.size(); ++k) {
          const auto c = static_cast<unsigned char>(s[k]);
          if (c == '\\' && k + 1 < s.size() && (s[k + 1] == 'u' || s[k + 1] == 'U')) {
            const std::size_t nd = s[k + 1] == 'u' ? 4 : 8;
            if (k + 2 + nd > s.size()) fail("UNICODE has a truncated \\u escape");
            std::uint32_t cp = 0;
            const auto r = std::from_chars(s.data() + k + 2, s.data() + k + 2 + nd, cp, 16);
            if (r.ec != std::errc() || r.ptr != s.data() + k + 2 + nd || cp > 0x10FFFF ||
                (cp >= 0xD800 && cp <= 0xDFFF))
              fail("UNICODE has a bad \\u escape");
            append_utf8(out, cp);
            k += 1 + nd;
          } else {
            append_utf8(out, c);
          }
        }
        push(make_str(std::move(out), false));
        break;
      }
      case 'X':
      case 0x8c:
      case 0x8d: {
        const std::uint64_t l = take_uint(op_ == 'X' ? 4 : op_ == 0x8c ? 1 : 8);
        const char* q = take(l);
        push(make_str(std::string(q, static_cast<std::size_t>(l)), true));
        break;
      }
      case 'B':
      case 'C':
      case 0x8e:
      case 0x96: {
        const std::uint64_t l = take_uint(op_ == 'B' ? 4 : op_ == 'C' ? 1 : 8);
        const char* q = take(l);
        push(make_bytes(std::string(q, static_cast<std::size_t>(l))));
        break;
      }
      // --- Containers.
      case ']':
        push(make(Obj::K::kList));
        break;
      case ')':
        push(make(Obj::K::kTuple));
        break;
      case '}':
        push(make(Obj::K::kDict));
        break;
      case 'l':
      case 't': {
        std::vector<Obj*> items = pop_mark();
        Obj* o = make(op_ == 'l' ? Obj::K::kList : Obj::K::kTuple);
        o->items = std::move(items);
        push(o);
        break;
      }
      case 0x85:
      case 0x86:
      case 0x87: {
        const std::size_t k = op_ - 0x84u;
        if (stack_.size() < floor() + k)
          fail("stack underflow: " + op() + " needs " + std::to_string(k) + " values");
        Obj* o = make(Obj::K::kTuple);
        o->items.assign(stack_.end() - static_cast<std::ptrdiff_t>(k), stack_.end());
        stack_.resize(stack_.size() - k);
        push(o);
        break;
      }
      case 'd': {
        const std::vector<Obj*> items = pop_mark();
        if (items.size() % 2) fail("DICT with an odd number of items");
        Obj* d = make(Obj::K::kDict);
        for (std::size_t k = 0; k < items.size(); k += 2) set_item(d, items[k], items[k + 1]);
        push(d);
        break;
      }
      case 'a': {
        Obj* v = pop();
        append(top(), v);
        break;
      }
      case 'e': {
        const std::vector<Obj*> items = pop_mark();
        Obj* l = top();
        if (l->k != Obj::K::kList) fail(op() + " to " + describe(l) + ", not a list");
        l->items.insert(l->items.end(), items.begin(), items.end());
        break;
      }
      case 's': {
        Obj* v = pop();
        Obj* k = pop();
        set_item(top(), k, v);
        break;
      }
      case 'u': {
        const std::vector<Obj*> items = pop_mark();
        if (items.size() % 2) fail("SETITEMS with an odd number of items");
        Obj* d = top();
        for (std::size_t k = 0; k < items.size(); k += 2) set_item(d, items[k], items[k + 1]);
        break;
      }
      case 0x8f:
      case 0x90:
      case 0x91:
        fail("sets are not read (" + op() + ", " + hex2(op_) + "): " + kWhatIsRead);
      // --- Stack manipulation.
      case '(':
        if (marks_.size() >= kMaxNesting) fail("nesting deeper than 256 (MARK)");
        marks_.push_back(stack_.size());
        break;
      case '0':
        if (stack_.size() > floor())
          stack_.pop_back();
        else if (!marks_.empty())
          pop_mark();
        else
          fail("stack underflow: POP on an empty stack");
        break;
      case '1':
        pop_mark();
        break;
      case '2':
        push(top());
        break;
      // --- Memo.
      case 'p':
        put(static_cast<std::uint64_t>(decimal(line(), false)));
        break;
      case 'q':
        put(take_uint(1));
        break;
      case 'r':
        put(take_uint(4));
        break;
      case 0x94:
        put(memo_.size());
        break;
      case 'g': {
        const std::int64_t id = decimal(line(), false);
        get(static_cast<std::uint64_t>(id));
        break;
      }
      case 'h':
        get(take_uint(1));
        break;
      case 'j':
        get(take_uint(4));
        break;
      // --- Framing.
      case 0x80: {
        const std::uint64_t v = take_uint(1);
        if (v > kMaxProtocol) fail("unsupported pickle protocol " + std::to_string(v));
        break;
      }
      case 0x95:
        need(take_uint(8));
        break;  // frames only group opcodes; their size must fit
      // --- Globals and the numpy callables.
      case 'c': {
        const std::string module = line();
        const std::string name = line();
        push(resolve_global(module, name));
        break;
      }
      case 0x93: {
        Obj* name = pop();
        Obj* module = pop();
        if (name->k != Obj::K::kStr || module->k != Obj::K::kStr)
          fail("STACK_GLOBAL needs two str, not " + describe(module) + " and " + describe(name));
        push(resolve_global(module->s, name->s));
        break;
      }
      case 'R': {
        Obj* args = pop();
        Obj* callable = pop();
        push(reduce(callable, args));
        break;
      }
      case 0x81: {
        Obj* args = pop();
        Obj* cls = pop();
        if (cls->k != Obj::K::kGlobal || cls->g != Global::kOrderedDict ||
            args->k != Obj::K::kTuple || !args->items.empty())
          fail("NEWOBJ of " + describe(cls) + " is not read: " + kWhatIsRead);
        push(make(Obj::K::kDict));
        break;
      }
      case 'b': {
        Obj* state = pop();
        build(top(), state);
        break;
      }
      case '.': {
        if (!marks_.empty()) fail("STOP with a MARK still open");
        Obj* root = pop();
        if (!stack_.empty())
          fail("STOP leaves " + std::to_string(stack_.size()) + " values on the stack");
        if (consumed) *consumed = pos_;
        return freeze(root);
      }
      // --- Refused.
      case 'i':
      case 'o':
      case 0x92:
        fail("refused opcode " + op() + " (" + hex2(op_) + "): it builds instances of classes; " +
             kWhatIsRead);
      case 'P':
      case 'Q':
        fail("refused opcode " + op() + " (" + hex2(op_) +
             "): persistent ids refer to objects outside the file");
      case 0x82:
      case 0x83:
      case 0x84:
        fail("refused opcode " + op() + " (" + hex2(op_) + "): extension registry codes");
      case 0x97:
      case 0x98:
        fail("refused opcode " + op() + " (" + hex2(op_) +
             "): protocol 5 out-of-band buffers are not in the file; pickle without "
             "buffer_callback");
      default:
        fail("unknown opcode " + hex2(op_));
    }
  }
}

std::size_t child_count(const Obj* o) {
  switch (o->k) {
    case Obj::K::kList:
    case Obj::K::kTuple:
      return o->items.size();
    case Obj::K::kDict:
      return 2 * o->dict.size();
    case Obj::K::kArray:
      return o->arr->objs.size();
    default:
      return 0;
  }
}

Obj* child(const Obj* o, std::size_t k) {
  switch (o->k) {
    case Obj::K::kDict:
      return k % 2 ? o->dict[k / 2].second : o->dict[k / 2].first;
    case Obj::K::kArray:
      return o->arr->objs[k];
    default:
      return o->items[k];
  }
}

void Parser::finish(Obj* o) {
  auto v = std::make_shared<Value>();
  std::uint64_t cost = 1;
  const auto add = [&](const Obj* c) { cost = std::min(cost + c->cost, budget_ + 1); };
  switch (o->k) {
    case Obj::K::kNone:
      v->type = Value::Type::kNone;
      break;
    case Obj::K::kBool:
      v->type = Value::Type::kBool, v->b = o->b;
      break;
    case Obj::K::kInt:
      v->type = Value::Type::kInt, v->i = o->i;
      break;
    case Obj::K::kFloat:
      v->type = Value::Type::kFloat, v->f = o->f;
      break;
    case Obj::K::kStr:
    case Obj::K::kBytes:
      v->type = o->k == Obj::K::kStr ? Value::Type::kStr : Value::Type::kBytes;
      v->s = o->s;
      cost += o->s.size() / 1024;
      break;
    case Obj::K::kList:
    case Obj::K::kTuple:
      v->type = o->k == Obj::K::kList ? Value::Type::kList : Value::Type::kTuple;
      v->items.reserve(o->items.size());
      for (const Obj* c : o->items) v->items.push_back(c->frozen), add(c);
      break;
    case Obj::K::kDict:
      v->type = Value::Type::kDict;
      v->dict.reserve(o->dict.size());
      for (const auto& [k, val] : o->dict)
        v->dict.emplace_back(k->frozen, val->frozen), add(k), add(val);
      break;
    case Obj::K::kArray: {
      if (!o->arr->built)
        fail_at(o->off, "an ndarray made here was never given its data (no BUILD)");
      v->type = Value::Type::kArray;
      auto nd = std::make_shared<NdArray>(std::move(o->arr->nd));
      nd->objects.reserve(o->arr->objs.size());
      for (const Obj* c : o->arr->objs) nd->objects.push_back(c->frozen), add(c);
      cost += nd->raw.size() / 1024;
      v->array = std::move(nd);
      break;
    }
    case Obj::K::kGlobal:
      fail_at(o->off, "the global " + o->s + " made here is used as a value: " + kWhatIsRead);
    case Obj::K::kDType:
      fail_at(o->off, "the numpy dtype made here is used as a value: " + std::string(kWhatIsRead));
  }
  o->cost = std::min(cost, budget_ + 1);
  if (o->cost > budget_)
    fail_at(o->off, "the structure made here expands to more than " + std::to_string(budget_) +
                        " nodes through shared references (a memo bomb?)");
  o->frozen = std::move(v);
  o->color = 2;
}

ValuePtr Parser::freeze(Obj* root) {
  struct Frame {
    Obj* o;
    std::size_t next;
  };
  std::vector<Frame> walk{{root, 0}};
  root->color = 1;
  while (!walk.empty()) {
    Frame& f = walk.back();
    if (f.next < child_count(f.o)) {
      Obj* c = child(f.o, f.next++);
      if (c->color == 2) continue;
      if (c->color == 1)
        fail_at(c->off, std::string("self-containing structure: the ") + kind_name(c->k) +
                            " made here contains itself");
      if (walk.size() >= kMaxNesting) fail_at(c->off, "nesting deeper than 256 containers");
      c->color = 1;
      walk.push_back({c, 0});
      continue;
    }
    finish(f.o);
    walk.pop_back();
  }
  return root->frozen;
}

// --- The .npy header of an object array (npy::parse_header refuses pickled dtypes).
struct ObjHeader {
  std::string descr;
  std::vector<std::size_t> shape;
  std::size_t data_offset = 0;
};

ObjHeader parse_object_header(const char* b, std::size_t size, const std::string& name) {
  if (size == 0) throw Error(name, "empty file (0 bytes), not a .npy file");
  if (size < 10 || std::memcmp(b, "\x93NUMPY", 6) != 0) {
    if (size >= 1 && static_cast<unsigned char>(b[0]) == 0x80)
      throw Error(name, "bad magic: this is a bare Python pickle, not a .npy file");
    throw Error(name, size < 10 && size >= 1 &&
                              std::memcmp(b, "\x93NUMPY", std::min<std::size_t>(size, 6)) == 0
                          ? "truncated header: file ends after " + std::to_string(size) + " bytes"
                          : "bad magic: not a .npy file (it does not start with \\x93NUMPY)");
  }
  const int major = static_cast<unsigned char>(b[6]);
  if (!((major == 1 || major == 2 || major == 3) && b[7] == 0))
    throw Error(name, "unsupported .npy format version " + std::to_string(major) + "." +
                          std::to_string(static_cast<unsigned char>(b[7])));
  const int len_bytes = major == 1 ? 2 : 4;
  const std::size_t pre = 8 + static_cast<std::size_t>(len_bytes);
  if (size < pre) throw Error(name, "truncated header: file ends inside the header length");
  const std::size_t hlen = static_cast<std::size_t>(load_uint(b + 8, len_bytes, false));
  if (hlen > size - pre)
    throw Error(name, "truncated header: header length is " + std::to_string(hlen) +
                          " bytes but the file has " + std::to_string(size - pre) +
                          " after the preamble");
  const std::string t(b + pre, hlen);
  ObjHeader h;
  h.data_offset = pre + hlen;
  // The dict literal numpy writes: {'descr': '|O', 'fortran_order': False, 'shape': (2,), }
  std::size_t i = 0;
  const auto bad = [&](const std::string& what) {
    throw Error(name,
                printable("header does not parse: " + what + " at offset " + std::to_string(i)));
  };
  const auto ws = [&] {
    while (i < t.size() && (t[i] == ' ' || t[i] == '\t' || t[i] == '\n' || t[i] == '\r')) ++i;
  };
  const auto str = [&] {
    if (i >= t.size() || (t[i] != '\'' && t[i] != '"')) bad("expected a quoted string");
    const char q = t[i++];
    const std::size_t e = t.find(q, i);
    if (e == std::string::npos) bad("unterminated string");
    std::string s = t.substr(i, e - i);
    i = e + 1;
    return s;
  };
  bool have_descr = false, have_shape = false, have_fortran = false;
  ws();
  if (i >= t.size() || t[i] != '{') bad("the header must start with '{'");
  ++i;
  for (;;) {
    ws();
    if (i < t.size() && t[i] == '}') break;
    const std::string key = str();
    ws();
    if (i >= t.size() || t[i] != ':') bad("expected ':'");
    ++i;
    ws();
    if (key == "descr") {
      if (i < t.size() && t[i] == '[')
        throw Error(name, "holds a structured array (record fields), not pickled Python objects");
      h.descr = str();
      have_descr = true;
    } else if (key == "fortran_order") {
      if (t.compare(i, 4, "True") == 0)
        i += 4;
      else if (t.compare(i, 5, "False") == 0)
        i += 5;
      else
        bad("expected True or False");
      have_fortran = true;
    } else if (key == "shape") {
      if (i >= t.size() || t[i] != '(') bad("expected '(' to start the shape");
      ++i;
      for (;;) {
        ws();
        if (i < t.size() && t[i] == ')') break;
        std::size_t v = 0;
        const auto r = std::from_chars(t.data() + i, t.data() + t.size(), v);
        if (r.ec != std::errc()) bad("expected a non-negative integer in the shape");
        i = static_cast<std::size_t>(r.ptr - t.data());
        h.shape.push_back(v);
        if (h.shape.size() > kMaxRank) bad("too many dimensions");
        ws();
        if (i < t.size() && t[i] == ',')
          ++i;
        else if (!(i < t.size() && t[i] == ')'))
          bad("expected ',' or ')' in the shape");
      }
      ++i;
      have_shape = true;
    } else {
      bad("unexpected key '" + key + "'");
    }
    ws();
    if (i < t.size() && t[i] == ',') {
      ++i;
      continue;
    }
    ws();
    if (!(i < t.size() && t[i] == '}')) bad("expected ',' or '}'");
  }
  if (!have_descr || !have_fortran || !have_shape) bad("missing key");
  return h;
}

}  // namespace

std::size_t NdArray::count() const {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  return n;
}

std::vector<double> NdArray::to_doubles(const std::string& name) const {
  if (is_object)
    throw Error(name, "an ndarray of Python objects (dtype object) has no numeric values");
  const std::size_t n = count();
  if (raw.size() != n * static_cast<std::size_t>(dtype.size))
    throw Error(name, "ndarray data does not match its shape " + npy::shape_str(shape));
  std::vector<double> out(n);
  npy::convert_elements<double>(dtype, raw.data(), n, out.data(), name);
  if (fortran_order) npy::fortran_order_to_c(shape, out);
  return out;
}

const char* Value::type_name() const {
  switch (type) {
    case Type::kNone:
      return "None";
    case Type::kBool:
      return "bool";
    case Type::kInt:
      return "int";
    case Type::kFloat:
      return "float";
    case Type::kStr:
      return "str";
    case Type::kBytes:
      return "bytes";
    case Type::kList:
      return "list";
    case Type::kTuple:
      return "tuple";
    case Type::kDict:
      return "dict";
    case Type::kArray:
      return "ndarray";
  }
  return "?";
}

const Value* Value::get(const std::string& key) const {
  if (type != Type::kDict) return nullptr;
  for (const auto& [k, v] : dict)
    if (k && k->type == Type::kStr && k->s == key) return v.get();
  return nullptr;
}

double Value::number(const std::string& name, const std::string& what) const {
  switch (type) {
    case Type::kInt:
      return static_cast<double>(i);
    case Type::kBool:
      return b ? 1.0 : 0.0;
    case Type::kFloat:
      return f;
    case Type::kArray:
      if (array && !array->is_object && array->count() == 1) return array->to_doubles(name)[0];
      throw Error(name, what + " is not a number (an ndarray of shape " +
                            npy::shape_str(array ? array->shape : std::vector<std::size_t>{}) +
                            (array && array->is_object ? " of objects)" : ")"));
    default:
      throw Error(name, what + " is not a number (a " + type_name() + ")");
  }
}

ValuePtr parse(const char* bytes, std::size_t size, const std::string& name,
               std::size_t* consumed) {
  return Parser(bytes, size, name, 0).run(consumed);
}

ValuePtr load_object_npy(const std::string& path) {
  std::vector<char> buf;
  files::read_all(path, buf);
  const ObjHeader h = parse_object_header(buf.data(), buf.size(), path);
  const std::string& d = h.descr;
  if (d != "|O" && d != "O" && d != "<O" && d != ">O" && d != "=O")
    throw Error(path, printable("holds a numeric array (dtype '" + d.substr(0, 40) +
                                "'), not pickled Python objects: read it as an array (npy::load)"));
  std::size_t used = 0;
  const ValuePtr v =
      Parser(buf.data() + h.data_offset, buf.size() - h.data_offset, path, h.data_offset)
          .run(&used);
  if (h.data_offset + used != buf.size())
    throw Error(path, std::to_string(buf.size() - h.data_offset - used) +
                          " bytes follow the pickle's STOP opcode at byte offset " +
                          std::to_string(h.data_offset + used - 1));
  if (v->type != Value::Type::kArray || !v->array->is_object)
    throw Error(path, std::string("the pickle holds ") +
                          (v->type == Value::Type::kInt ? "an " : "a ") + v->type_name() +
                          ", not the object ndarray the header announces");
  if (v->array->shape != h.shape)
    throw Error(path, "the pickled ndarray has shape " + npy::shape_str(v->array->shape) +
                          ", the header announces " + npy::shape_str(h.shape));
  if (h.shape.empty()) return v->array->objects.at(0);
  return v;
}

}  // namespace h3d::pickle
