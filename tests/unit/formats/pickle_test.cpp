// The safe pickle reader: what numpy's np.save(..., allow_pickle=True) writes (MDM's results.npy)
// read exactly, across protocols 0-5, against Debian's python3-numpy as a peer; and every kind of
// hostile or damaged pickle refused with an h3d::Error, never executed, never a crash.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "formats/pickle.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using pickle::Value;
using pickle::ValuePtr;
using Type = pickle::Value::Type;

namespace {

const char kPython[] = "/usr/bin/python3";

bool have_numpy() {
  static const bool ok = std::filesystem::exists(kPython) &&
                         test::run(std::string(kPython) + " -c 'import numpy'") == 0;
  return ok;
}

#define REQUIRE_NUMPY()                                                                        \
  do {                                                                                         \
    if (!have_numpy())                                                                         \
      GTEST_SKIP() << "/usr/bin/python3 with numpy is absent (apt-get install python3-numpy)"; \
  } while (0)

// Bytes of a string literal, embedded NULs included.
#define B(lit) std::string(lit, sizeof(lit) - 1)

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

// Helpers every generator script starts with: dump() writes a bare pickle, dump_npy() the .npy
// np.save writes for an object (header '|O', shape ()) but with the pickle protocol chosen.
const char kPreamble[] = R"PY(
import io, pickle, sys
import numpy as np
def hdr(shape=()):
    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, {'descr': '|O', 'fortran_order': False, 'shape': shape})
    return b.getvalue()
def dump(name, obj, protocol):
    open(name, 'wb').write(pickle.dumps(obj, protocol=protocol))
def dump_npy(name, obj, protocol):
    a = np.empty((), dtype=object)
    a[()] = obj
    open(name, 'wb').write(hdr() + pickle.dumps(a, protocol=protocol))
)PY";

// Runs a Python script (after kPreamble) in `dir`; false (with a test failure) when it fails.
bool python(const std::string& dir, const std::string& script) {
  write_file(dir + "/gen.py", std::string(kPreamble) + script);
  std::string out;
  const int rc = test::run("cd '" + dir + "' && " + kPython + " gen.py", &out);
  EXPECT_EQ(rc, 0) << out;
  return rc == 0;
}

ValuePtr parse(const std::string& bytes, const std::string& name = "mem.pkl") {
  return pickle::parse(bytes.data(), bytes.size(), name);
}

// The message of the h3d::Error that f throws ("" and a failure when it throws nothing or
// something else).
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw something else than h3d::Error: " << e.what();
    return "";
  }
  ADD_FAILURE() << "no error";
  return "";
}

std::string parse_error(const std::string& bytes, const std::string& name = "mem.pkl") {
  return error_of([&] { parse(bytes, name); });
}

// A .npy of dtype object, shape () around `pickle_bytes` (the 128-byte header np.save writes).
std::string object_npy(const std::string& pickle_bytes, const std::string& shape = "()") {
  std::string dict = "{'descr': '|O', 'fortran_order': False, 'shape': " + shape + ", }";
  dict.append(128 - 10 - dict.size() - 1, ' ');
  dict += '\n';
  std::string out("\x93NUMPY\x01\x00", 8);
  out += static_cast<char>(dict.size() & 0xFF);
  out += static_cast<char>(dict.size() >> 8);
  return out + dict + pickle_bytes;
}

// A protocol-0 pickle of an ndarray written by hand, for data that numpy would never write.
std::string p0_array(const std::string& shape, const std::string& dtype, const std::string& data,
                     const std::string& fortran = "I00\n") {
  return "cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR"
         "(I1\n(" +
         shape + "tcnumpy\ndtype\n(S'" + dtype +
         "'\nI00\nI01\ntR"
         "(I3\nS'<'\nNNNI-1\nI-1\nI0\ntb" +
         fortran + data + "tb.";
}

std::string u8le(std::uint64_t v, int n) {
  std::string s;
  for (int k = 0; k < n; ++k) s += static_cast<char>((v >> (8 * k)) & 0xFF);
  return s;
}

std::vector<std::string> keys(const Value& d) {
  std::vector<std::string> out;
  for (const auto& kv : d.dict) out.push_back(kv.first->s);
  return out;
}

const Value& at(const Value& d, const std::string& key) {
  const Value* v = d.get(key);
  if (!v) throw std::runtime_error("no key " + key);
  return *v;
}

// The sample of kSampleScript, as every protocol must read it.
const char kSampleScript[] = R"PY(
shared = [7]
obj = {
    'none': None, 't': True, 'f': False, 'i': -5, 'i1000': 1000, 'i70000': 70000,
    'big': 2**62 + 3, 'min': -2**63, 'max': 2**63 - 1, 'fl': 1.25, 'neg': -0.1, 'inf': float('inf'),
    's': 'h\u00e9llo \u2615 \U0001d11e\\ \n', 'es': '', 'b': b'\x00\xff\n\\', 'eb': b'',
    'list': [1, [2, [3, 'x']], (4, 5)], 'tuple': (1, 'a', (None,)), 'nested': {'k': {'j': [1.5]}},
    'keys': {1: 'one', (2, 'two'): 'tuple', None: 'none', b'x': 'bytes', 2.5: 'float'},
    'f32': np.float32(1.5), 'i64': np.int64(-3), 'u8': np.uint8(200), 'b_': np.bool_(True),
    'f16': np.float16(0.5), 'f64': np.float64(-2.25),
    'a_f4': np.arange(6, dtype='<f4').reshape(2, 3),
    'a_f8be': (np.arange(6).reshape(3, 2) / 4).astype('>f8'),
    'a_fort': np.asfortranarray(np.arange(24, dtype='<i4').reshape(2, 3, 4) - 5),
    'a_bool': np.array([True, False, True]),
    'a_u2be': np.array([1, 65535, 256], dtype='>u2'),
    'a_i1': np.array([-128, 0, 127], dtype='i1'),
    'a_i8be': np.array([-2**40, 3], dtype='>i8'),
    'a_u8': np.array([2**64 - 1], dtype='u8'),
    'a_f16': np.array([0.5, -2, 65504], dtype='f2'),
    'a_empty': np.zeros((0, 3), dtype='f4'),
    'a_0d': np.array(3.5),
    'a_obj': np.array(['x', 1, None], dtype=object),
    'a_objf': np.asfortranarray(np.array([[1, 'a'], [2, 'b']], dtype=object)),
    'shared': [shared, shared],
}
for p in range(6):
    dump('p%d.pkl' % p, obj, p)
    dump_npy('p%d.npy' % p, obj, p)
)PY";

void check_sample(const Value& v, int protocol) {
  SCOPED_TRACE("protocol " + std::to_string(protocol));
  ASSERT_EQ(v.type, Type::kDict);
  EXPECT_EQ(v.dict.size(), 40u);
  EXPECT_EQ(keys(v).front(), "none");
  EXPECT_EQ(keys(v).back(), "shared");
  EXPECT_EQ(at(v, "none").type, Type::kNone);
  EXPECT_EQ(at(v, "t").type, Type::kBool);
  EXPECT_TRUE(at(v, "t").b);
  EXPECT_EQ(at(v, "f").type, Type::kBool);
  EXPECT_FALSE(at(v, "f").b);
  EXPECT_EQ(at(v, "i").type, Type::kInt);
  EXPECT_EQ(at(v, "i").i, -5);
  EXPECT_EQ(at(v, "i1000").i, 1000);
  EXPECT_EQ(at(v, "i70000").i, 70000);
  EXPECT_EQ(at(v, "big").i, (std::int64_t{1} << 62) + 3);
  EXPECT_EQ(at(v, "min").i, std::numeric_limits<std::int64_t>::min());
  EXPECT_EQ(at(v, "max").i, std::numeric_limits<std::int64_t>::max());
  EXPECT_EQ(at(v, "fl").type, Type::kFloat);
  EXPECT_EQ(at(v, "fl").f, 1.25);
  EXPECT_EQ(at(v, "neg").f, -0.1);
  EXPECT_TRUE(std::isinf(at(v, "inf").f));
  EXPECT_EQ(at(v, "s").type, Type::kStr);
  EXPECT_EQ(at(v, "s").s, "h\xC3\xA9llo \xE2\x98\x95 \xF0\x9D\x84\x9E\\ \n");
  EXPECT_EQ(at(v, "es").type, Type::kStr);
  EXPECT_EQ(at(v, "es").s, "");
  EXPECT_EQ(at(v, "b").type, Type::kBytes);
  EXPECT_EQ(at(v, "b").s, std::string("\x00\xff\n\\", 4));
  EXPECT_EQ(at(v, "eb").type, Type::kBytes);
  EXPECT_EQ(at(v, "eb").s, "");

  const Value& l = at(v, "list");
  ASSERT_EQ(l.type, Type::kList);
  ASSERT_EQ(l.items.size(), 3u);
  EXPECT_EQ(l.items[0]->i, 1);
  ASSERT_EQ(l.items[1]->type, Type::kList);
  EXPECT_EQ(l.items[1]->items[1]->items[1]->s, "x");
  EXPECT_EQ(l.items[2]->type, Type::kTuple);
  EXPECT_EQ(l.items[2]->items[1]->i, 5);
  const Value& t = at(v, "tuple");
  ASSERT_EQ(t.type, Type::kTuple);
  ASSERT_EQ(t.items.size(), 3u);
  EXPECT_EQ(t.items[1]->s, "a");
  EXPECT_EQ(t.items[2]->items[0]->type, Type::kNone);
  EXPECT_EQ(at(at(at(v, "nested"), "k"), "j").items.at(0)->f, 1.5);

  const Value& k = at(v, "keys");
  ASSERT_EQ(k.dict.size(), 5u);
  EXPECT_EQ(k.dict[0].first->i, 1);
  EXPECT_EQ(k.dict[0].second->s, "one");
  EXPECT_EQ(k.dict[1].first->type, Type::kTuple);
  EXPECT_EQ(k.dict[1].first->items[1]->s, "two");
  EXPECT_EQ(k.dict[2].first->type, Type::kNone);
  EXPECT_EQ(k.dict[3].first->type, Type::kBytes);
  EXPECT_EQ(k.dict[4].first->f, 2.5);
  EXPECT_EQ(k.get("x"), nullptr) << "b'x' is not the str key 'x'";

  // numpy scalars are plain numbers.
  EXPECT_EQ(at(v, "f32").type, Type::kFloat);
  EXPECT_EQ(at(v, "f32").f, 1.5);
  EXPECT_EQ(at(v, "i64").type, Type::kInt);
  EXPECT_EQ(at(v, "i64").i, -3);
  EXPECT_EQ(at(v, "u8").i, 200);
  EXPECT_EQ(at(v, "b_").type, Type::kBool);
  EXPECT_TRUE(at(v, "b_").b);
  EXPECT_EQ(at(v, "f16").f, 0.5);
  EXPECT_EQ(at(v, "f64").f, -2.25);

  const auto arr = [&](const std::string& key) -> const pickle::NdArray& {
    const Value& a = at(v, key);
    if (a.type != Type::kArray || !a.array) throw std::runtime_error(key + " is not an array");
    return *a.array;
  };
  EXPECT_EQ(arr("a_f4").shape, (std::vector<std::size_t>{2, 3}));
  EXPECT_EQ(arr("a_f4").dtype, (npy::DType{npy::Kind::kFloat, 4, false}));
  EXPECT_EQ(arr("a_f4").to_doubles("t"), (std::vector<double>{0, 1, 2, 3, 4, 5}));
  EXPECT_TRUE(arr("a_f8be").dtype.big_endian);
  EXPECT_EQ(arr("a_f8be").shape, (std::vector<std::size_t>{3, 2}));
  EXPECT_EQ(arr("a_f8be").to_doubles("t"), (std::vector<double>{0, .25, .5, .75, 1, 1.25}));
  EXPECT_TRUE(arr("a_fort").fortran_order);
  EXPECT_EQ(arr("a_fort").shape, (std::vector<std::size_t>{2, 3, 4}));
  std::vector<double> c_order(24);
  for (int k2 = 0; k2 < 24; ++k2) c_order[k2] = k2 - 5;
  EXPECT_EQ(arr("a_fort").to_doubles("t"), c_order) << "Fortran data must come back in C order";
  EXPECT_EQ(arr("a_fort").raw.substr(4, 4), u8le(7, 4))
      << "raw bytes stay in Fortran order (stored element 1 is [1,0,0] = 7)";
  EXPECT_EQ(arr("a_bool").dtype.kind, npy::Kind::kBool);
  EXPECT_EQ(arr("a_bool").to_doubles("t"), (std::vector<double>{1, 0, 1}));
  EXPECT_EQ(arr("a_u2be").to_doubles("t"), (std::vector<double>{1, 65535, 256}));
  EXPECT_EQ(arr("a_i1").to_doubles("t"), (std::vector<double>{-128, 0, 127}));
  EXPECT_EQ(arr("a_i8be").to_doubles("t"), (std::vector<double>{-1099511627776.0, 3}));
  EXPECT_EQ(arr("a_u8").to_doubles("t"), (std::vector<double>{18446744073709551615.0}));
  EXPECT_EQ(arr("a_f16").to_doubles("t"), (std::vector<double>{0.5, -2, 65504}));
  EXPECT_EQ(arr("a_empty").shape, (std::vector<std::size_t>{0, 3}));
  EXPECT_EQ(arr("a_empty").count(), 0u);
  EXPECT_TRUE(arr("a_empty").to_doubles("t").empty());
  EXPECT_TRUE(arr("a_0d").shape.empty());
  EXPECT_EQ(arr("a_0d").count(), 1u);
  EXPECT_EQ(at(v, "a_0d").number("t", "a_0d"), 3.5);
  ASSERT_TRUE(arr("a_obj").is_object);
  ASSERT_EQ(arr("a_obj").objects.size(), 3u);
  EXPECT_EQ(arr("a_obj").objects[0]->s, "x");
  EXPECT_EQ(arr("a_obj").objects[1]->i, 1);
  EXPECT_EQ(arr("a_obj").objects[2]->type, Type::kNone);
  ASSERT_EQ(arr("a_objf").objects.size(), 4u);
  EXPECT_EQ(arr("a_objf").objects[1]->s, "a") << "object arrays are in C order";
  EXPECT_EQ(arr("a_objf").objects[2]->i, 2);

  const Value& sh = at(v, "shared");
  ASSERT_EQ(sh.items.size(), 2u);
  EXPECT_EQ(sh.items[0].get(), sh.items[1].get()) << "one list referenced twice stays one node";
  EXPECT_EQ(sh.items[0]->items.at(0)->i, 7);
}

}  // namespace

TEST(Pickle, MdmResultsNpyMatchesNumpyElementForElement) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, R"PY(
rng = np.random.default_rng(7)
motion = rng.standard_normal((2, 22, 3, 40)).astype(np.float32)
text = ['a person walks forward and waves', 'une personne saute \u2014 \u00e7a va \u2615']
lengths = np.array([40, 31], dtype=np.int64)
np.save('results.npy', {'motion': motion, 'text': text, 'lengths': lengths,
                        'num_samples': 2, 'num_repetitions': 1}, allow_pickle=True)
np.save('motion.npy', motion)
np.save('lengths.npy', lengths)
open('text.txt', 'w', encoding='utf-8').write('\n'.join(text))
)PY"));
  const ValuePtr v = pickle::load_object_npy(dir + "/results.npy");
  ASSERT_EQ(v->type, Type::kDict);
  EXPECT_EQ(keys(*v), (std::vector<std::string>{"motion", "text", "lengths", "num_samples",
                                                "num_repetitions"}));
  const Value* motion = v->get("motion");
  ASSERT_TRUE(motion && motion->type == Type::kArray);
  EXPECT_EQ(motion->array->shape, (std::vector<std::size_t>{2, 22, 3, 40}));
  EXPECT_EQ(motion->array->dtype.name(), "float32");
  const auto ref = npy::load<float>(dir + "/motion.npy");
  const std::vector<double> got = motion->array->to_doubles("results.npy");
  ASSERT_EQ(got.size(), ref.data.size());
  for (std::size_t k = 0; k < got.size(); ++k)
    ASSERT_EQ(static_cast<float>(got[k]), ref.data[k]) << "element " << k;
  const auto ref_len = npy::load<std::int64_t>(dir + "/lengths.npy");
  const std::vector<double> len = v->get("lengths")->array->to_doubles("results.npy");
  ASSERT_EQ(len.size(), 2u);
  EXPECT_EQ(len[0], static_cast<double>(ref_len.data[0]));
  EXPECT_EQ(len[1], 31.0);
  const Value* text = v->get("text");
  ASSERT_TRUE(text && text->type == Type::kList);
  ASSERT_EQ(text->items.size(), 2u);
  const std::string lines = read_file(dir + "/text.txt");
  EXPECT_EQ(text->items[0]->s + "\n" + text->items[1]->s, lines);
  EXPECT_EQ(v->get("num_samples")->number("results.npy", "num_samples"), 2.0);
  EXPECT_EQ(v->get("num_repetitions")->number("results.npy", "num_repetitions"), 1.0);
  EXPECT_EQ(v->get("absent"), nullptr);
}

TEST(Pickle, EveryProtocolReadsTheSameValues) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, kSampleScript));
  for (int p = 0; p <= 5; ++p) {
    const std::string bare = read_file(dir + "/p" + std::to_string(p) + ".pkl");
    ASSERT_FALSE(bare.empty());
    std::size_t used = 0;
    const ValuePtr v = pickle::parse(bare.data(), bare.size(), "p.pkl", &used);
    EXPECT_EQ(used, bare.size());
    check_sample(*v, p);
    check_sample(*pickle::load_object_npy(dir + "/p" + std::to_string(p) + ".npy"), p);
  }
  // Protocol 5 writes arrays in-band as BYTEARRAY8 through numpy's _frombuffer.
  EXPECT_NE(read_file(dir + "/p5.pkl").find("_frombuffer"), std::string::npos);
  EXPECT_NE(read_file(dir + "/p5.pkl").find('\x96'), std::string::npos);
}

TEST(Pickle, ObjectArraysAndNumericNpyFiles) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, R"PY(
np.save('objs.npy', np.array(['a', 2, None, [1]], dtype=object), allow_pickle=True)
np.save('objs2.npy', np.asfortranarray(np.array([[1, 'a'], [2, 'b']], dtype=object)), allow_pickle=True)
np.save('numeric.npy', np.arange(3, dtype=np.float32))
)PY"));
  const ValuePtr a = pickle::load_object_npy(dir + "/objs.npy");
  ASSERT_EQ(a->type, Type::kArray);
  ASSERT_TRUE(a->array->is_object);
  EXPECT_EQ(a->array->shape, (std::vector<std::size_t>{4}));
  ASSERT_EQ(a->array->objects.size(), 4u);
  EXPECT_EQ(a->array->objects[0]->s, "a");
  EXPECT_EQ(a->array->objects[3]->type, Type::kList);
  EXPECT_CONTAINS(error_of([&] { a->array->to_doubles("objs.npy"); }), "objs.npy: ");
  EXPECT_CONTAINS(error_of([&] { a->number("objs.npy", "the value"); }),
                  "the value is not a number");
  const ValuePtr b = pickle::load_object_npy(dir + "/objs2.npy");
  ASSERT_EQ(b->array->objects.size(), 4u);
  EXPECT_EQ(b->array->objects[1]->s, "a");
  EXPECT_EQ(b->array->objects[2]->i, 2);
  const std::string e = error_of([&] { pickle::load_object_npy(dir + "/numeric.npy"); });
  EXPECT_CONTAINS(e, dir + "/numeric.npy: ");
  EXPECT_CONTAINS(e, "read it as an array");
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/missing.npy"); }), "missing.npy");
}

TEST(Pickle, NpyWrapperIsChecked) {
  const std::string dir = test::scratch_dir();
  const std::string good = "\x80\x02K\x05.";  // protocol 2: the int 5, not an object array
  write_file(dir + "/int.npy", object_npy(good));
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/int.npy"); }),
                  "holds an int, not the object ndarray");
  const std::string arr0 = p0_array("", "O8",
                                    "(lp0\nK\x07"
                                    "a",
                                    "I00\n");  // 0-d object: [7]
  write_file(dir + "/ok.npy", object_npy(arr0));
  EXPECT_EQ(pickle::load_object_npy(dir + "/ok.npy")->i, 7);
  write_file(dir + "/shape.npy", object_npy(arr0, "(1,)"));
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/shape.npy"); }),
                  "the header announces (1,)");
  write_file(dir + "/trail.npy", object_npy(arr0 + "junk"));
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/trail.npy"); }),
                  "4 bytes follow the pickle");
  write_file(dir + "/bare.pkl", arr0);
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/bare.pkl"); }), "not a .npy");
  // Offsets in messages are offsets in the file: the pickle starts after the 128-byte header.
  write_file(dir + "/bad.npy", object_npy("\x80\x02\xff"));
  EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/bad.npy"); }),
                  "unknown opcode 0xff at byte offset 130");
}

TEST(Pickle, MaliciousGlobalsAreRefusedAndNeverRun) {
  const std::string dir = test::scratch_dir();
  const std::string marker = dir + "/pwned";
  const std::string cmd = "touch " + marker;
  const auto binunicode = [](const std::string& s) { return "X" + u8le(s.size(), 4) + s; };
  struct Case {
    std::string what, bytes;
  };
  const std::vector<Case> cases = {
      {"os.system", "cos\nsystem\n(S'" + cmd + "'\ntR."},
      {"posix.system", "cposix\nsystem\n(S'" + cmd + "'\ntR."},
      {"builtins.eval",
       "\x80\x03"
       "cbuiltins\neval\n(S'__import__(\"os\").system(\"" +
           cmd + "\")'\ntR."},
      {"__builtin__.eval", "c__builtin__\neval\n(S'1'\ntR."},
      {"subprocess.Popen", "csubprocess\nPopen\n((S'touch'\nS'" + marker + "'\nltR."},
      {"os.system", std::string("\x80\x04", 2) + binunicode("os") + "\x94" + binunicode("system") +
                        "\x94\x93\x94" + binunicode(cmd) + "\x94\x85R\x94."},
      {"builtins.exec", std::string("\x80\x04\x8c\x08"
                                    "builtins\x8c\x04"
                                    "exec\x93") +
                            binunicode("import os; os.system('" + cmd + "')") + "\x85R."},
      // After a harmless start: a dict whose value is the call.
      {"os.system", "(dp0\nS'a'\ncos\nsystem\n(S'" + cmd + "'\ntRs."},
      // A module that merely looks like numpy's.
      {"numpy.core.multiarray.system", "cnumpy.core.multiarray\nsystem\n."},
      {"numpy.load", "cnumpy\nload\n."},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    const std::string e = parse_error(c.bytes, "evil.pkl");
    EXPECT_CONTAINS(e, "evil.pkl: refused global " + c.what + " at byte offset ");
    EXPECT_CONTAINS(e, "only numpy arrays, numbers, strings, lists, tuples and dicts are read");
    write_file(dir + "/evil.npy", object_npy(c.bytes));
    EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/evil.npy"); }),
                    "refused global " + c.what);
    EXPECT_FALSE(std::filesystem::exists(marker)) << "the payload ran";
  }
  // The fixtures are live: Python's own pickle does run the first and the STACK_GLOBAL one.
  if (have_numpy()) {
    for (int k : {0, 5}) {
      write_file(dir + "/live.pkl", cases[k].bytes);
      test::run(std::string(kPython) + " -c \"import pickle; pickle.load(open('" + dir +
                "/live.pkl', 'rb'))\"");
      EXPECT_TRUE(std::filesystem::exists(marker)) << "fixture " << k << " is not a real exploit";
      std::filesystem::remove(marker);
    }
  }
}

TEST(Pickle, RefusedUnknownAndMisusedOpcodes) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"(ios\nsystem\nS'x'\n.", "refused opcode INST (0x69)"},
      {"(]o.", "refused opcode OBJ (0x6f)"},
      {"Pfoo\n.", "refused opcode PERSID"},
      {"NQ.", "refused opcode BINPERSID"},
      {"\x82\x01.", "refused opcode EXT1"},
      {B("\x83\x01\x00."), "refused opcode EXT2"},
      {std::string("\x84\x01\x00\x00\x00.", 6), "refused opcode EXT4"},
      {"\x80\x04)}\x92.", "refused opcode NEWOBJ_EX"},
      {"\x80\x05\x97.", "refused opcode NEXT_BUFFER (0x97)"},
      {"\x80\x05\x98.", "READONLY_BUFFER"},
      {"\x80\x04\x8f.", "sets are not read (EMPTY_SET"},
      {"\x80\x04(K\x01\x91.", "sets are not read (FROZENSET"},
      {"\xff", "unknown opcode 0xff at byte offset 0"},
      {"\x80\x02\xfe", "unknown opcode 0xfe at byte offset 2"},
      {"\x80\x06.", "unsupported pickle protocol 6"},
      {".", "stack underflow"},
      {"Na.", "stack underflow"},
      {"t.", "TUPLE without a MARK"},
      {"1.", "POP_MARK without a MARK"},
      {"(N.", "STOP with a MARK still open"},
      {"NN.", "STOP leaves 1 values on the stack"},
      {"(N\x86.", "stack underflow: TUPLE2"},
      {"\x80\x02h\x05.", "memo id 5 was never stored (BINGET)"},
      {"g3\n.", "memo id 3 was never stored (GET)"},
      {std::string("j\x00\x00\x01\x00.", 6), "memo id 65536 was never stored"},
      {"}]Ns.", "unhashable dict key: a list"},
      {"}(}Nu.", "unhashable dict key: a dict"},
      {"}(]tNs.", "unhashable dict key: a list"},
      {"(NNNd.", "DICT with an odd number of items"},
      {"}Na.", "APPEND to a dict, not a list"},
      {"]NNs.", "SETITEM into a list, not a dict"},
      {"\x8a\x09" + std::string(9, '\x01') + ".", "int beyond 64 bits"},
      {std::string("\x8b\x09\x00\x00\x00", 5) + std::string(9, '\x01') + ".", "int beyond 64 bits"},
      {"L9223372036854775808L\n.", "int beyond 64 bits"},
      {"I-9223372036854775809\n.", "int beyond 64 bits"},
      {"Ifoo\n.", "INT is not an integer"},
      {"F1.5x\n.", "FLOAT is not a number"},
      {"S'abc\n.", "STRING is not quoted"},
      {std::string("X\x02\x00\x00\x00\xff\xfe.", 8), "not valid UTF-8"},
      {"N)R.", "REDUCE calls a None"},
      {"cnumpy\ndtype\nNR.", "not a tuple"},
      {"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\ndtype\n(I0\ntS'b'\ntR.",
       "subtype must be numpy.ndarray, not the global numpy.dtype"},
      {"cnumpy\nndarray\n)R.", "numpy.ndarray is only read as the subtype"},
      {"cnumpy\ndtype\n.", "the global numpy.dtype made here is used as a value"},
      {"cnumpy\ndtype\n(S'f4'\ntR.", "the numpy dtype made here is used as a value"},
      {"]Nb.", "BUILD on a list is not read"},
      {"c_codecs\nencode\n(Vx\nVutf-8\ntR.", "only latin1 is read"},
      {"c_codecs\nencode\n(V\\u20ac\nVlatin1\ntR.", "beyond latin-1"},
      {"cbuiltins\nbytes\n(I1\ntR.", "only the empty bytes"},
      {"ccollections\nOrderedDict\n(I1\ntR.", "with arguments is not read"},
      {"\x80\x02"
       "cnumpy.core.multiarray\nscalar\n(cnumpy\ndtype\n(S'f4'\ntRS'ab'\ntR.",
       "float32 scalar has 2 bytes of data, not 4"},
      {"cnumpy.core.multiarray\nscalar\n(cnumpy\ndtype\n(S'u8'\ntRS'"
       "\\xff\\xff\\xff\\xff\\xff\\xff\\xff\\xff'\ntR.",
       "beyond the int64 range"},
      {p0_array("I3\n", "i4", "S'12345678'\n"),
       "array data is 8 bytes, but shape (3,) int32 needs 12"},
      {p0_array("I2\n", "O8", "(lp0\nI1\na"), "has 1 elements, not 2"},
      {p0_array("I2\n", "f4", "(lp0\nI1\naI2\na"), "ndarray data must be bytes, not a list"},
      {p0_array("I1\n", "f4", "S'1234'\n", "N"), "Fortran flag is a None"},
      {p0_array("L1099511627776L\n", "f4", "S'1234'\n"), "needs 4398046511104"},
      {p0_array("L4611686018427387904L\nL4611686018427387904L\n", "f4", "S''\n"),
       "is too large to be real"},
      {p0_array("I-1\n", "f4", "S''\n"), "must hold non-negative ints"},
      {"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR.",
       "an ndarray made here was never given its data (no BUILD) at byte offset 63"},
  };
  for (const auto& [bytes, expect] : cases) {
    SCOPED_TRACE(bytes);
    const std::string e = parse_error(bytes, "bad.pkl");
    EXPECT_CONTAINS(e, "bad.pkl: ");
    EXPECT_CONTAINS(e, expect);
    EXPECT_CONTAINS(e, "at byte offset");
  }
  // A BUILD twice on one array.
  std::string twice = p0_array("I1\n", "f4", "S'1234'\n");
  twice.pop_back();  // STOP
  EXPECT_CONTAINS(
      parse_error(twice + "(I1\n(I1\ntcnumpy\ndtype\n(S'f4'\nI00\nI01\ntRI00\nS'1234'\ntb."),
      "BUILD on an ndarray that already has its data");
}

TEST(Pickle, UnsupportedDtypesAreNamed) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, R"PY(
dump('c8.pkl', np.zeros(2, np.complex64), 3)
dump('u3.pkl', np.array(['abc'], dtype='U3'), 3)
dump('rec.pkl', np.zeros(2, dtype=[('a', 'f4'), ('b', 'i4')]), 3)
dump('m8.pkl', np.array(['2020-01-01'], dtype='datetime64[D]'), 3)
dump('oob.pkl', np.arange(3), 5)
buffers = []
open('oob5.pkl', 'wb').write(pickle.dumps(np.arange(3), protocol=5, buffer_callback=buffers.append))
dump('set.pkl', {1, 2}, 4)
)PY"));
  const auto err = [&](const std::string& f) { return parse_error(read_file(dir + "/" + f), f); };
  EXPECT_CONTAINS(err("c8.pkl"), "unsupported numpy dtype 'c8' (complex numbers)");
  EXPECT_CONTAINS(err("u3.pkl"), "unsupported numpy dtype 'U3' (strings)");
  EXPECT_CONTAINS(err("rec.pkl"), "unsupported numpy dtype 'V8'");
  EXPECT_CONTAINS(err("m8.pkl"), "unsupported numpy dtype 'M8' (dates or times)");
  EXPECT_CONTAINS(err("oob5.pkl"), "refused opcode NEXT_BUFFER");
  EXPECT_CONTAINS(err("set.pkl"), "sets are not read");
  const ValuePtr in_band = parse(read_file(dir + "/oob.pkl"));
  EXPECT_EQ(in_band->array->to_doubles("t"), (std::vector<double>{0, 1, 2}));
}

TEST(Pickle, SharedReferencesAndMutationsThroughThem) {
  // L = []; outer = [L]; then 5 is appended to L through the memo: the outer list sees it.
  const std::string b =
      B("\x80\x02]q\x00"
        "0]h\x00"
        "ah\x00"
        "K\x05"
        "a0h\x00"
        "a.");
  const ValuePtr v = parse(b);
  ASSERT_EQ(v->type, Type::kList);
  ASSERT_EQ(v->items.size(), 2u);
  EXPECT_EQ(v->items[0].get(), v->items[1].get());
  ASSERT_EQ(v->items[0]->items.size(), 1u);
  EXPECT_EQ(v->items[0]->items[0]->i, 5);
  // A modest DAG (2^10 paths, 10 nodes) is fine and keeps its sharing.
  std::string dag =
      B("\x80\x02]q\x00"
        "0");
  for (int k = 0; k < 10; ++k)
    dag +=
        B("(h\x00h\x00lq\x00"
          "0");
  dag += B("h\x00.");
  const ValuePtr d = parse(dag);
  EXPECT_EQ(d->items[0].get(), d->items[1].get());
  EXPECT_EQ(d->items[0]->items[0].get(), d->items[1]->items[1].get());
}

TEST(Pickle, DictKeysCompareAsInPython) {
  // {1: 'a', True: 'b', 1.0: 'c', 'k': 1, 'k': 2} is {1: 'c', 'k': 2} in Python.
  const std::string b =
      "}(K\x01S'a'\n\x88S'b'\nG?\xf0" + std::string(6, '\0') + "S'c'\nS'k'\nK\x01S'k'\nK\x02u.";
  const ValuePtr v = parse(b);
  ASSERT_EQ(v->dict.size(), 2u);
  EXPECT_EQ(v->dict[0].first->type, Type::kInt);
  EXPECT_EQ(v->dict[0].second->s, "c");
  EXPECT_EQ(v->get("k")->i, 2);
  // Tuple keys nested deeper than 256 are refused.
  std::string deep = "}" + std::string(1, ')');
  for (int k = 0; k < 300; ++k) deep += "\x85";
  EXPECT_CONTAINS(parse_error(deep + "Ns."), "nested deeper than 256");
}

TEST(Pickle, SelfContainingStructuresAreRefused) {
  // Hand-written: a list appended into itself; a dict holding a list holding the dict.
  EXPECT_CONTAINS(parse_error(std::string("]q\x00h\x00", 5) + "a."), "self-containing structure");
  EXPECT_CONTAINS(parse_error(std::string("}q\x00S'k'\n]q\x01h\x00", 13) + "as."),
                  "self-containing structure");
  if (!have_numpy()) GTEST_SKIP() << "/usr/bin/python3 with numpy is absent";
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, R"PY(
l = []; l.append(l); dump('l.pkl', l, 2)
d = {}; d['d'] = d; dump('d.pkl', d, 4)
a = []; b = [a]; a.append(b); dump('ab.pkl', {'x': a}, 3)
o = np.empty(1, dtype=object); o[0] = o; dump('o.pkl', o, 3)
t = ([],); t[0].append(t); dump('t.pkl', t, 0)
)PY"));
  for (const char* f : {"l.pkl", "d.pkl", "ab.pkl", "o.pkl", "t.pkl"})
    EXPECT_CONTAINS(parse_error(read_file(dir + "/" + f), f), "self-containing structure");
}

TEST(Pickle, DeepNestingIsRefused) {
  EXPECT_CONTAINS(parse_error(std::string(100000, '(') + "."), "nesting deeper than 256 (MARK)");
  EXPECT_CONTAINS(parse_error(std::string(100000, ']') + std::string(99999, 'a') + "."),
                  "nesting deeper than 256");
  EXPECT_CONTAINS(parse_error(")" + std::string(100000, '\x85') + "."), "nesting deeper than 256");
  EXPECT_CONTAINS(parse_error(std::string(100000, '}') + std::string(99999, 'a') + "."),
                  "APPEND to a dict");
  // 200 levels are fine.
  const ValuePtr v = parse(std::string(200, ']') + std::string(199, 'a') + ".");
  const Value* p = v.get();
  int depth = 1;
  while (!p->items.empty()) p = p->items[0].get(), ++depth;
  EXPECT_EQ(depth, 200);
}

TEST(Pickle, HugeLengthFieldsAreRefusedWithoutAllocating) {
  const std::string big8 = u8le(std::uint64_t{1} << 63, 8);
  const std::string max8 = std::string(8, '\xff');
  for (const std::string& b :
       {"\x8e" + big8, "\x8d" + max8, "\x96" + big8, "\x95" + big8, "X" + std::string(4, '\xff'),
        "B" + std::string(4, '\xff'), std::string("\x8b\xff\xff\xff\x7f", 5)}) {
    SCOPED_TRACE(b);
    EXPECT_CONTAINS(parse_error(b + "xyz."), "truncated");
  }
  EXPECT_CONTAINS(parse_error("T" + std::string(4, '\xff') + "."), "negative length");
  EXPECT_CONTAINS(parse_error("\x8b" + std::string(4, '\xff') + "."), "negative length");
}

TEST(Pickle, MemoBombIsRefused) {
  // 64 levels of a list holding its predecessor twice: 2^64 nodes once expanded.
  std::string bomb =
      B("\x80\x02]q\x00"
        "0");
  for (int k = 0; k < 64; ++k)
    bomb +=
        B("(h\x00h\x00lq\x00"
          "0");
  bomb += B("h\x00.");
  const std::string e = parse_error(bomb, "bomb.pkl");
  EXPECT_CONTAINS(e, "bomb.pkl: the structure made here expands to more than");
  EXPECT_CONTAINS(e, "memo bomb");
  // The same through tuples used as a dict key.
  std::string key =
      B("\x80\x02}K\x00q\x00"
        "0");
  for (int k = 0; k < 64; ++k)
    key +=
        B("h\x00h\x00\x86q\x00"
          "0");
  key += B("h\x00Ns.");
  EXPECT_CONTAINS(parse_error(key), "dict key expands");
  // One 64 KiB bytes object rebuilt into thousands of arrays, and one 64 KiB key hashed into
  // thousands of dicts: bounded copies, not quadratic time and memory.
  const std::string big = "B" + u8le(65536, 4) + std::string(65536, 'x') +
                          B("q\x00"
                            "0");
  std::string arrays = big;
  const std::string one = p0_array("I16384\n", "f4", B("h\x00"));
  for (int k = 0; k < 5000; ++k) arrays += one.substr(0, one.size() - 1) + "0";
  EXPECT_CONTAINS(parse_error(arrays + "N."), "bytes through shared references");
  std::string dicts = big;
  for (int k = 0; k < 5000; ++k)
    dicts +=
        B("}h\x00"
          "Ns0");
  EXPECT_CONTAINS(parse_error(dicts + "N."), "bytes through shared references");
}

TEST(Pickle, EveryTruncationIsAnError) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, std::string(kSampleScript) + R"PY(
np.save('results.npy', {'motion': np.ones((2, 22, 3, 40), np.float32), 'text': ['a', 'b'],
                        'lengths': np.array([40, 40])}, allow_pickle=True)
np.save('small.npy', {'text': ['a\u00e9'], 'n': 3}, allow_pickle=True)
)PY"));
  const std::string results = read_file(dir + "/results.npy");
  ASSERT_GT(results.size(), 128u);
  std::vector<std::string> pickles = {results.substr(128)};
  for (int p = 0; p <= 5; ++p)
    pickles.push_back(read_file(dir + "/p" + std::to_string(p) + ".pkl"));
  for (const std::string& good : pickles) {
    ASSERT_NO_THROW(parse(good));
    for (std::size_t n = 0; n < good.size(); ++n) {
      try {
        pickle::parse(good.data(), n, "t.pkl");
        ADD_FAILURE() << "a prefix of " << n << " of " << good.size() << " bytes parsed";
      } catch (const Error& e) {
        if (std::string(e.what()).find("at byte offset") == std::string::npos)
          ADD_FAILURE() << e.what();
      }
    }
  }
  const std::string small = read_file(dir + "/small.npy");
  ASSERT_NO_THROW(pickle::load_object_npy(dir + "/small.npy"));
  for (std::size_t n = 0; n < small.size(); ++n) {
    write_file(dir + "/cut.npy", small.substr(0, n));
    EXPECT_CONTAINS(error_of([&] { pickle::load_object_npy(dir + "/cut.npy"); }), "cut.npy: ");
  }
}

TEST(Pickle, RandomByteFlipsParseOrThrow) {
  REQUIRE_NUMPY();
  const std::string dir = test::scratch_dir();
  ASSERT_TRUE(python(dir, kSampleScript));
  std::vector<std::string> sources;
  for (int p = 0; p <= 5; ++p)
    sources.push_back(read_file(dir + "/p" + std::to_string(p) + ".pkl"));
  std::mt19937 rng(20240611);
  int errors = 0, parsed = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    std::string b = sources[static_cast<std::size_t>(trial) % sources.size()];
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k) {
      const std::size_t at_pos = rng() % b.size();
      if (rng() % 8 == 0)
        b.erase(at_pos, 1);  // sometimes a deletion
      else
        b[at_pos] = static_cast<char>(rng() & 0xFF);
    }
    try {
      const ValuePtr v = pickle::parse(b.data(), b.size(), "flip.pkl");
      ++parsed;
      ASSERT_TRUE(v);
    } catch (const Error&) {
      ++errors;
    } catch (const std::exception& e) {
      FAIL() << "trial " << trial << ": not an h3d::Error: " << e.what();
    }
  }
  EXPECT_GT(errors, 1000);
  EXPECT_GT(parsed, 10) << "flips inside data bytes still parse";
}

TEST(Pickle, ValueAccessors) {
  const ValuePtr v = parse("(S'n'\nI3\nS'x'\nF2.5\nS's'\nS'str'\nS'l'\n(lp0\nI1\nad.");
  EXPECT_STREQ(v->type_name(), "dict");
  EXPECT_EQ(v->get("n")->number("f.pkl", "n"), 3.0);
  EXPECT_EQ(v->get("x")->number("f.pkl", "x"), 2.5);
  EXPECT_STREQ(v->get("s")->type_name(), "str");
  EXPECT_STREQ(v->get("l")->type_name(), "list");
  EXPECT_EQ(v->get("l")->get("n"), nullptr);
  EXPECT_EQ(error_of([&] { v->get("s")->number("f.pkl", "num_samples"); }),
            "f.pkl: num_samples is not a number (a str)");
  EXPECT_CONTAINS(error_of([&] { v->number("f.pkl", "the root"); }), "the root is not a number");
  const ValuePtr a = parse(p0_array("I2\n", "f4", "S'\\x00\\x00\\x80?\\x00\\x00\\x00@'\n"));
  EXPECT_STREQ(a->type_name(), "ndarray");
  EXPECT_EQ(a->array->to_doubles("a"), (std::vector<double>{1, 2}));
  EXPECT_CONTAINS(error_of([&] { a->number("a.pkl", "arr"); }),
                  "arr is not a number (an ndarray of shape (2,))");
  const ValuePtr one = parse(p0_array("I1\n", "f4", "S'\\x00\\x00\\x80?'\n"));
  EXPECT_EQ(one->number("a.pkl", "one"), 1.0);
  EXPECT_STREQ(parse("N.")->type_name(), "None");
  EXPECT_STREQ(parse("\x88.")->type_name(), "bool");
  EXPECT_EQ(parse("\x88.")->number("b", "b"), 1.0);
  EXPECT_STREQ(parse(").")->type_name(), "tuple");
  EXPECT_STREQ(parse("C\x01x.")->type_name(), "bytes");
  EXPECT_STREQ(parse("G?\xf0" + std::string(6, '\0') + ".")->type_name(), "float");
}
