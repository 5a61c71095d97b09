# export: TorchScript and ONNX files of the trained networks, proven equal to LibTorch, and the
# bundle manifest. Reads checkpoints (models/) and their runs' configs (recipe/); ONNX is
# written with the onnx library (ModelProto + checker) and checked with OpenCV DNN.
find_package(OpenSSL REQUIRED)
airtrack_library(airtrack_export TORCH DEPS airtrack_recipe airtrack_models airtrack_data
                 airtrack_core onnx onnx_proto OpenSSL::Crypto)
