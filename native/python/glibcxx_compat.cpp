// manylinux_2_28's libstdc++ (GCC 8's, GLIBCXX_3.4.25) for the Python module: torch-sys's C++,
// compiled here with GCC 12's headers, calls three libstdc++ exports newer than that (3.4.26:
// ostringstream's default constructor; 3.4.29: stringbuf::str() &&, __throw_bad_array_new_length).
// Instantiating the two stream templates and defining the throw helper here gives the module
// its own copies, so it asks libstdc++ for nothing newer (tests/test_runtime_install.py).
#include <new>
#include <sstream>

namespace std {
[[noreturn]] void __throw_bad_array_new_length() { throw bad_array_new_length(); }
}  // namespace std

template class std::basic_stringbuf<char>;
template class std::basic_ostringstream<char>;
