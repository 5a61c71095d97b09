# export: TorchScript and ONNX files of the trained networks, proven equal to LibTorch, and the
# bundle manifest. Uses train's checkpoint loaders; ONNX is written with the onnx library
# (ModelProto + checker) and checked with OpenCV DNN.
find_package(OpenSSL REQUIRED)
airtrack_library(airtrack_export TORCH DEPS airtrack_train airtrack_data airtrack_models
                 airtrack_core onnx onnx_proto OpenSSL::Crypto)
