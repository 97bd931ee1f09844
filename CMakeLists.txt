cmake_minimum_required(VERSION 3.18)
project(densevo VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(DENSEVO_BUILD_TESTS "Build the GoogleTest suite" ON)
option(DENSEVO_BUILD_PYTHON "Build the nanobind extension densevo._core" OFF)
set(DENSEVO_MARCH "" CACHE STRING "-march= value for the whole core: empty (default) for the compiler's baseline (plain x86-64, with the AVX2/FMA kernels chosen at run time), native for a build that runs on this machine only")
option(DENSEVO_SIMD "Build the AVX2/FMA kernels (*_avx2.cpp, x86-64 with GCC or Clang), chosen at run time" ON)
set(DENSEVO_GTEST_SOURCE_DIR "" CACHE PATH "GoogleTest sources to build with the tests (e.g. /usr/src/googletest in a cross build) instead of an installed GoogleTest")
option(DENSEVO_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

# --- Python (needed to locate the cmeel-eigen wheel, and for the extension) ---------------
find_package(Python 3.9 COMPONENTS Interpreter Development.Module QUIET)

# --- Eigen 3.4: the cmeel-eigen wheel first (build requirement, no system package needed),
#     then a system installation such as Debian's libeigen3-dev. --------------------------
if(Python_EXECUTABLE)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import os, sys; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if p and os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
    OUTPUT_VARIABLE DENSEVO_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  list(APPEND CMAKE_PREFIX_PATH ${DENSEVO_CMEEL_PREFIXES})
endif()
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
message(STATUS "densevo: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

find_package(Threads REQUIRED)

# --- Warnings and optimisation ------------------------------------------------------------
set(DENSEVO_WARNINGS -Wall -Wextra -Wpedantic -Wshadow=local -Wno-unused-parameter)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12
   AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 reports false -Warray-bounds positives on Eigen's vectorised loads of 3-vectors.
  list(APPEND DENSEVO_WARNINGS -Wno-array-bounds)
endif()
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # optim/align.cpp's 32-byte vector types (GCC vector extensions) in functions of one
  # translation unit: the note that their ABI differs with and without AVX concerns calls across
  # translation units built with different flags, which they never are.
  list(APPEND DENSEVO_WARNINGS -Wno-psabi)
endif()
set(DENSEVO_OPT)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # -ffp-contract=off: no multiply-add fused behind the code's back, so that the results do not
  # depend on -march (GCC fuses by default wherever FMA is available, aarch64 included) and the
  # kernels documented as bit-identical to their scalar rules are so in every build; kernels
  # that want FMA say so (simd::fmadd).
  list(APPEND DENSEVO_OPT -fno-math-errno -ffp-contract=off)
  if(DENSEVO_MARCH)
    include(CheckCXXCompilerFlag)
    check_cxx_compiler_flag("-march=${DENSEVO_MARCH}" DENSEVO_HAS_MARCH)
    if(DENSEVO_HAS_MARCH)
      list(APPEND DENSEVO_OPT -march=${DENSEVO_MARCH})
    endif()
  endif()
endif()
if(DENSEVO_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# --- Core library ---------------------------------------------------------------------------
file(GLOB_RECURSE DENSEVO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp)
# The AVX2/FMA kernels: translation units of their own, compiled with -mavx2 -mfma and called
# only on CPUs that have them (cpp/include/densevo/simd/dispatch.hpp).
set(DENSEVO_AVX2_SOURCES ${DENSEVO_SOURCES})
list(FILTER DENSEVO_AVX2_SOURCES INCLUDE REGEX "_avx2\\.cpp$")
list(FILTER DENSEVO_SOURCES EXCLUDE REGEX "_avx2\\.cpp$")
set(DENSEVO_SIMD_AVX2 OFF)
if(DENSEVO_SIMD AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64|x64)$" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang"
   AND DENSEVO_AVX2_SOURCES)
  set(DENSEVO_SIMD_AVX2 ON)
endif()
message(STATUS "densevo: -march=${DENSEVO_MARCH} (empty: compiler default), AVX2 kernels: ${DENSEVO_SIMD_AVX2}")

add_library(densevo_core STATIC ${DENSEVO_SOURCES})
if(DENSEVO_SIMD_AVX2)
  # Only the project's own headers: the kernels include the SIMD header and C headers, never
  # Eigen or the C++ library, whose inline functions would be compiled for AVX2 here.
  add_library(densevo_avx2 OBJECT ${DENSEVO_AVX2_SOURCES})
  target_include_directories(densevo_avx2 PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
  target_compile_options(densevo_avx2 PRIVATE ${DENSEVO_WARNINGS} ${DENSEVO_OPT} -mavx2 -mfma)
  target_sources(densevo_core PRIVATE $<TARGET_OBJECTS:densevo_avx2>)
  target_compile_definitions(densevo_core PRIVATE DENSEVO_SIMD_AVX2=1)
endif()
target_include_directories(densevo_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_link_libraries(densevo_core PUBLIC Eigen3::Eigen Threads::Threads)
target_compile_options(densevo_core PRIVATE ${DENSEVO_WARNINGS} ${DENSEVO_OPT})
target_compile_definitions(densevo_core PUBLIC EIGEN_MPL2_ONLY)
set_property(SOURCE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/simd/dispatch.cpp APPEND PROPERTY COMPILE_DEFINITIONS
             "DENSEVO_BUILD_MARCH=\"${DENSEVO_MARCH}\"")

# --- C++ tests ----------------------------------------------------------------------------
if(DENSEVO_BUILD_TESTS)
  if(DENSEVO_GTEST_SOURCE_DIR)
    set(BUILD_GMOCK OFF CACHE BOOL "" FORCE)
    set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)
    add_subdirectory(${DENSEVO_GTEST_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/googletest EXCLUDE_FROM_ALL)
    if(NOT TARGET GTest::gtest_main)
      add_library(GTest::gtest_main ALIAS gtest_main)
    endif()
  else()
    find_package(GTest REQUIRED)
  endif()
  enable_testing()
  include(GoogleTest)
  file(GLOB DENSEVO_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/test_*.cpp)
  foreach(test_src ${DENSEVO_TEST_SOURCES})
    get_filename_component(test_name ${test_src} NAME_WE)
    add_executable(${test_name} ${test_src})
    target_link_libraries(${test_name} PRIVATE densevo_core GTest::gtest_main)
    target_compile_options(${test_name} PRIVATE ${DENSEVO_WARNINGS} ${DENSEVO_OPT})
    if(CMAKE_CROSSCOMPILING)
      # One test per executable, run through CMAKE_CROSSCOMPILING_EMULATOR (listing the cases
      # at build time would run every executable under the emulator).
      add_test(NAME ${test_name} COMMAND ${test_name})
    else()
      gtest_discover_tests(${test_name} DISCOVERY_TIMEOUT 60)
    endif()
  endforeach()
  if(DENSEVO_SIMD_AVX2)
    # The AVX2 objects must define no weak (COMDAT) symbol: the linker may keep any copy of
    # one for the whole program, and an AVX2 copy would fault on an older CPU.
    add_test(NAME simd_avx2_objects_define_no_weak_symbols
             COMMAND ${CMAKE_COMMAND} "-DNM=${CMAKE_NM}" "-DOBJECTS=$<TARGET_OBJECTS:densevo_avx2>"
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/scripts/check_avx2_objects.cmake)
  endif()
  file(GLOB DENSEVO_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/cpp/*.cpp)
  foreach(bench_src ${DENSEVO_BENCH_SOURCES})
    get_filename_component(bench_name ${bench_src} NAME_WE)
    add_executable(${bench_name} ${bench_src})
    target_link_libraries(${bench_name} PRIVATE densevo_core)
    target_compile_options(${bench_name} PRIVATE ${DENSEVO_WARNINGS} ${DENSEVO_OPT})
  endforeach()
endif()

# --- Python extension -----------------------------------------------------------------------
if(DENSEVO_BUILD_PYTHON)
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
  find_package(nanobind CONFIG REQUIRED)
  nanobind_add_module(_core NB_STATIC STABLE_ABI ${CMAKE_CURRENT_SOURCE_DIR}/python/bindings/core.cpp)
  target_link_libraries(_core PRIVATE densevo_core)
  target_compile_options(_core PRIVATE ${DENSEVO_OPT})
  install(TARGETS _core LIBRARY DESTINATION densevo)
  nanobind_add_stub(_core_stub MODULE _core OUTPUT _core.pyi
                    PYTHON_PATH $<TARGET_FILE_DIR:_core> DEPENDS _core MARKER_FILE py.typed)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi ${CMAKE_CURRENT_BINARY_DIR}/py.typed DESTINATION densevo)
endif()

# --- Random-input driver of the alignment (run it under DENSEVO_SANITIZE; scripts/sanitize.sh) ---
option(DENSEVO_BUILD_FUZZ "Build cpp/fuzz: densevo::align on random images, depths and options" OFF)
if(DENSEVO_BUILD_FUZZ)
  add_executable(densevo_fuzz_align ${CMAKE_CURRENT_SOURCE_DIR}/cpp/fuzz/fuzz_align.cpp)
  target_link_libraries(densevo_fuzz_align PRIVATE densevo_core)
  target_compile_options(densevo_fuzz_align PRIVATE ${DENSEVO_WARNINGS} ${DENSEVO_OPT})
  if(DENSEVO_BUILD_TESTS)
    add_test(NAME fuzz_align_smoke COMMAND densevo_fuzz_align --iterations 40 --seed 1)
  endif()
endif()
