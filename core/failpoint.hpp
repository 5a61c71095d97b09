#pragma once
// Named crash points for the crash-safety tests (tests/apps/crash_test.cpp). With
// AIRTRACK_FAILPOINT=<name> (or <name>:<n>) in the environment, the first (n-th) time the process
// reaches failpoint("<name>") it sends itself SIGKILL: a real kill -9 at a chosen moment (no
// destructor, flush or atexit runs), so a test can check what a crash there leaves behind and
// that a rerun completes. Unset, a failpoint is a load and a compare.
//
// The failpoints: generate.frames (a flight's frames written, before its sidecar), mine.frame (a
// frame's detections and mark appended), export.model (a model's files in place, before the
// manifest), eval.tracked (the chain has run, before the metrics are written).

namespace airtrack {

void failpoint(const char* name);

}  // namespace airtrack
