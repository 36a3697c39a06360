"""Plain-PyTorch reference for the Pro3D engine (no mmcv/mmdet). Defines every layer and graph the
C++ engine implements; golden files written from it are the engine's definition of correct."""
