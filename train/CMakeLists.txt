# train: the trainer, its loaders and the align, detect and classify tasks. It uses the
# inference building blocks (pipeline: the aligned pairs, so training sees the frames inference
# sees) and the metrics (eval: matching for mining and validation).
airtrack_library(airtrack_train TORCH DEPS airtrack_recipe airtrack_pipeline airtrack_eval airtrack_models airtrack_losses airtrack_data airtrack_core)
