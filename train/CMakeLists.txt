# train uses the inference building blocks (pipeline: the Aligner, so training sees the same
# aligned pairs as inference) and the metrics (eval: matching for mining and validation).
airtrack_library(airtrack_train TORCH DEPS airtrack_pipeline airtrack_eval airtrack_models airtrack_losses airtrack_data airtrack_core)
