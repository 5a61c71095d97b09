// The `airtrack` command. All logic lives in the library; see cli.cpp for the plumbing.
#include "apps/airtrack/cli.hpp"

int main(int argc, char** argv) { return airtrack::cli::run(argc, argv); }
