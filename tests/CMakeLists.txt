# Tests: unit, conformance (vs ../shared/reference), interop (python3-numpy), robustness.
find_package(GTest REQUIRED)
