# Fails when an AVX2 object file (the *_avx2.cpp kernels) defines a weak or COMDAT symbol.
#
#   cmake -DNM=<nm> "-DOBJECTS=<obj>;<obj>..." -P scripts/check_avx2_objects.cmake
#
# Why: an inline function or template instantiated in a translation unit compiled with -mavx2
# is emitted there as a weak symbol (in a COMDAT group); the linker keeps one of the copies of
# all translation units for the whole program, and if it keeps the AVX2 one, code that runs on
# every CPU ends up calling AVX2 instructions (SIGILL on a CPU without them). The kernels keep
# to raw-pointer functions with external linkage and helpers with internal linkage, which
# this check confirms: no symbol of type W/w (weak), V/v (weak object) or u (GNU unique).
if(NOT NM OR NOT OBJECTS)
  message(FATAL_ERROR "check_avx2_objects: pass -DNM=<nm> and -DOBJECTS=<list of object files>")
endif()
set(bad "")
set(checked 0)
foreach(obj IN LISTS OBJECTS)
  execute_process(COMMAND "${NM}" -C --defined-only "${obj}" OUTPUT_VARIABLE out RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "check_avx2_objects: ${NM} failed on ${obj}: ${err}")
  endif()
  # Brackets (in demangled names such as [abi:cxx11]) would stop CMake from splitting the list.
  string(REPLACE "[" "(" out "${out}")
  string(REPLACE "]" ")" out "${out}")
  string(REPLACE "\n" ";" lines "${out}")
  set(strong 0)
  foreach(line IN LISTS lines)
    if(line MATCHES "^[0-9a-fA-F]* *([A-Za-z]) (.*)$")
      set(type "${CMAKE_MATCH_1}")
      set(name "${CMAKE_MATCH_2}")  # before the next MATCHES overwrites CMAKE_MATCH_*
      if(type MATCHES "^[WwVvu]$")
        string(APPEND bad "  ${obj}: ${type} ${name}\n")
      elseif(type STREQUAL "T")
        math(EXPR strong "${strong} + 1")
      endif()
    endif()
  endforeach()
  if(strong EQUAL 0)
    # A check that found nothing to look at would pass for the wrong reason.
    message(FATAL_ERROR "check_avx2_objects: ${obj} defines no global function (not an object file of kernels?)")
  endif()
  math(EXPR checked "${checked} + 1")
endforeach()
if(bad)
  message(FATAL_ERROR "check_avx2_objects: weak/COMDAT symbols in AVX2 objects (they could replace the "
                      "generic copies program-wide):\n${bad}")
endif()
message(STATUS "check_avx2_objects: ${checked} AVX2 object(s), no weak or COMDAT symbols")
