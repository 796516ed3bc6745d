#pragma once
/// @file
/// @brief A small, safe reader of Python pickles: only what numpy's `np.save(...,
/// allow_pickle=True)` writes for the results of text-to-motion generators (MDM's `results.npy`: a
/// dict of arrays, lists of captions, numbers). It understands protocols 0-5 for None, bools, ints,
/// floats, str, bytes, lists, tuples and dicts, and numpy arrays and scalars through numpy's own
/// reconstruct globals; any other global (`os.system`, `builtins.eval`, `subprocess.*`, ...) is
/// refused with an error naming it, before anything of the file is used. Nothing in a pickle is
/// ever executed: the allowed globals are recognised by name and rebuilt here.
///
/// Allowed globals (module.name): `numpy.core.multiarray._reconstruct`,
/// `numpy._core.multiarray._reconstruct`, `numpy.ndarray` (only as _reconstruct's subtype),
/// `numpy.dtype`, `numpy.core.multiarray.scalar`, `numpy._core.multiarray.scalar`,
/// `numpy.core.numeric._frombuffer`, `numpy._core.numeric._frombuffer` (protocol 5's in-band
/// arrays), `_codecs.encode` (protocol 0-2 bytes, latin-1 only), `builtins.bytes` and
/// `__builtin__.bytes` (protocol 0-2 empty bytes, no arguments), `collections.OrderedDict` (read as
/// a dict). Dtypes read: float16/32/64, int8-64, uint8-64, bool and object, either byte order;
/// others (complex, strings, structured, dates) are refused with a message naming the dtype.
///
/// Python 2 `str` (STRING opcodes) is read as kStr when ASCII, kBytes otherwise; text must be valid
/// UTF-8 (lone surrogates are refused). Dict keys compare as in Python (1 == 1.0 == True); a later
/// duplicate key replaces the value and keeps the first position. Sets are refused.
///
/// Damaged input gets an h3d::Error naming the file and the offset: truncation, unknown or refused
/// opcodes, stack underflow, bad memo references, a dict key that is not hashable here, an array
/// whose data does not match its shape and dtype, self-containing structures, nesting deeper than
/// 256 or a structure that expands to far more than the file's size (shared references: the
/// expanded node count is bounded by 8 x the pickle's size + 65536, bytes copied out of shared
/// objects by 8 x its size + 1 MiB).

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "formats/npy.hpp"

namespace h3d::pickle {

struct Value;
using ValuePtr = std::shared_ptr<const Value>;

/// @brief A numpy array rebuilt from a pickle: numeric (dtype + raw little- or big-endian bytes as
/// stored) or of Python objects (`objects`, one per element, C order).
struct NdArray {
  std::vector<std::size_t> shape;
  bool fortran_order = false;
  bool is_object = false;         ///< dtype 'O'
  npy::DType dtype;               ///< numeric dtype when !is_object
  std::string raw;                ///< element bytes as stored, when !is_object
  std::vector<ValuePtr> objects;  ///< when is_object
  std::size_t count() const;      ///< number of elements (1 for a 0-d array)
  /// @brief The elements converted to double in C (row-major) order. Numeric arrays only (float,
  /// int, uint, bool); @throws h3d::Error(name, ...) for object arrays.
  std::vector<double> to_doubles(const std::string& name) const;
};

/// @brief One value of the subset. Lists and tuples share `items`; dicts keep their insertion
/// order in `dict`. A numpy scalar (np.float32(1.5), np.int64(3)) is read as kFloat / kInt.
struct Value {
  enum class Type { kNone, kBool, kInt, kFloat, kStr, kBytes, kList, kTuple, kDict, kArray };
  Type type = Type::kNone;
  bool b = false;
  std::int64_t i = 0;                               ///< kInt (ints beyond 64 bits are refused)
  double f = 0;                                     ///< kFloat
  std::string s;                                    ///< kStr (UTF-8) and kBytes
  std::vector<ValuePtr> items;                      ///< kList, kTuple
  std::vector<std::pair<ValuePtr, ValuePtr>> dict;  ///< kDict
  std::shared_ptr<const NdArray> array;             ///< kArray

  /// @brief "dict", "list", "ndarray", ... for messages.
  const char* type_name() const;
  /// @brief The value of a str key of a dict, or nullptr (not a dict, or no such key).
  const Value* get(const std::string& key) const;
  /// @brief kInt, kBool, kFloat, or a 0-d / one-element numeric array, as a number.
  /// @throws h3d::Error(name, "<what> is not a number") otherwise.
  double number(const std::string& name, const std::string& what) const;
};

/// @brief Parses one pickle (up to its STOP opcode) from `bytes`; `consumed` receives the number of
/// bytes read. @throws h3d::Error naming `name` on anything outside the subset or damaged.
ValuePtr parse(const char* bytes, std::size_t size, const std::string& name,
               std::size_t* consumed = nullptr);

/// @brief Reads a `.npy` file whose dtype is 'O' (what `np.save` writes for a dict or a list with
/// allow_pickle): the header, then the pickle of the object array. Returns the array's single
/// element for a 0-d array (MDM's dict), otherwise the object array itself (kArray).
/// @throws h3d::Error naming the file on any problem (including a numeric .npy: use npy::load).
ValuePtr load_object_npy(const std::string& path);

}  // namespace h3d::pickle
