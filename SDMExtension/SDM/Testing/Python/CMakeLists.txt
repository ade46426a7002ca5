# SDMTest (in SDM.py) is registered by slicer_add_python_unittest in the module's CMakeLists.txt;
# the scene conversion (SDMLib) is tested outside Slicer by tests/test_slicer_scene.py (slicer-core).
