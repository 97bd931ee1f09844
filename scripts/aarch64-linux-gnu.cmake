# CMake toolchain for a cross build to 64-bit ARM Linux with Debian's g++-aarch64-linux-gnu,
# whose programs run here under qemu-user (.ci/run):
#   cmake -S . -B build/aarch64 -DCMAKE_TOOLCHAIN_FILE=scripts/aarch64-linux-gnu.cmake \
#         -DDENSEVO_GTEST_SOURCE_DIR=/usr/src/googletest -DPython_EXECUTABLE=$(command -v python)
# Eigen is header-only and comes from the cmeel-eigen wheel of that Python, like in a native build.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
# Packages (Eigen's CMake files in the wheel of the host's Python) are found outside the root.
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu)
