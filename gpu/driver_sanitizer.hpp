#pragma once
// LeakSanitizer and the OpenGL driver (gpu-internal; context.cpp calls it).
//
// Mesa's drivers keep allocations for the life of the process that they never free (shader
// caches, llvmpipe's JIT state), and eglTerminate dlcloses the DRI driver. LeakSanitizer runs
// at exit, after that: the frames of such an allocation then belong to no loaded module, print
// as "(<unknown module>)", and no `leak:` suppression can match them — so a sanitizer build of
// any program that made a GL context failed its leak check, or passed only where the driver
// happened not to leak (issue "defects", item 1).
//
// The fix has two halves, both here and both compiled only into sanitizer builds:
//  - pin_driver_modules() marks every loaded GL-driver module RTLD_NODELETE, so dlclose keeps it
//    mapped until the process ends and LeakSanitizer can still name its frames;
//  - __lsan_default_suppressions() (the hook the sanitizer runtime calls at start-up) suppresses
//    leaks whose stack passes through those modules, by module name.
// A leak in tvz's own code has no driver frame in its stack and is still reported; the test
// tests/sanitizer/lsan_test.sh proves it with a child that leaks on purpose after GL work.

namespace tvz::gpu::detail {

// True in builds with LeakSanitizer (ASan or LSan), where the two halves above are active.
bool leak_sanitizer_active();

// Marks every loaded module of the GL driver stack (see kDriverModules in the .cpp) as
// RTLD_NODELETE. Idempotent and cheap; a no-op without LeakSanitizer. Call it once the driver is
// loaded (after a context is made current) and again before tearing a context down, since the
// driver may load modules lazily.
void pin_driver_modules();

}  // namespace tvz::gpu::detail
