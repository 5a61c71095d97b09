# The synthetic AOT-layout generator: scenes, intruders and distractors rendered at physical size.
airtrack_library(airtrack_synth DEPS airtrack_data airtrack_core)
