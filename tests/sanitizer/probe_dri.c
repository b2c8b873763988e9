/* A stand-in for a GL driver module in tests/sanitizer/lsan_test.sh: it keeps an allocation it
 * never frees, as Mesa's drivers do, and is dlclose'd before the leak check, as eglTerminate
 * unloads Mesa's DRI driver. Its file name ends in "_dri.so", so gpu/driver_sanitizer.cpp
 * treats it as a driver module. */
#include <stdlib.h>
#include <string.h>

__attribute__((noinline)) void tvz_probe_driver_keeps_memory(void) {
  char* p = malloc(16);
  char* volatile q = realloc(p, 128); /* the size and call of the report */
  if (q) memset(q, 1, 128);
  q = NULL;
}
