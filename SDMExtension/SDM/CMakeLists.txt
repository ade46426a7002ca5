#-----------------------------------------------------------------------------
set(MODULE_NAME SDM)

#-----------------------------------------------------------------------------
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ${MODULE_NAME}Lib/__init__.py
  ${MODULE_NAME}Lib/charts.py
  ${MODULE_NAME}Lib/colormap.py
  ${MODULE_NAME}Lib/coords.py
  ${MODULE_NAME}Lib/inputs.py
  ${MODULE_NAME}Lib/outputs.py
  ${MODULE_NAME}Lib/scene.py
  )

set(MODULE_PYTHON_RESOURCES
  Resources/Icons/${MODULE_NAME}.png
  Resources/UI/${MODULE_NAME}.ui
  Resources/requirements.txt
  )

#-----------------------------------------------------------------------------
slicerMacroBuildScriptedModule(
  NAME ${MODULE_NAME}
  SCRIPTS ${MODULE_PYTHON_SCRIPTS}
  RESOURCES ${MODULE_PYTHON_RESOURCES}
  WITH_GENERIC_TESTS
  )

#-----------------------------------------------------------------------------
# sdm_logic, the analysis package at the repository root, ships inside the extension: its
# sources are copied next to SDM.py (the scripted-modules folder, on Slicer's Python path) at
# build time and installed with the module, so an installed extension needs no source checkout.
get_filename_component(SDM_LOGIC_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../.." REALPATH)
file(GLOB_RECURSE SDM_LOGIC_SCRIPTS RELATIVE "${SDM_LOGIC_ROOT}" CONFIGURE_DEPENDS
  "${SDM_LOGIC_ROOT}/sdm_logic/*.py"
  )
ctkMacroCompilePythonScript(
  TARGET_NAME ${MODULE_NAME}Logic
  SCRIPTS "${SDM_LOGIC_SCRIPTS}"
  SOURCE_DIR "${SDM_LOGIC_ROOT}"
  DESTINATION_DIR ${CMAKE_BINARY_DIR}/${Slicer_QTSCRIPTEDMODULES_LIB_DIR}
  INSTALL_DIR ${Slicer_INSTALL_QTSCRIPTEDMODULES_LIB_DIR}
  NO_INSTALL_SUBDIR
  )

#-----------------------------------------------------------------------------
if(BUILD_TESTING)

  # Register the unittest subclass in the main script as a ctest.
  # Note that the test will also be available at runtime.
  slicer_add_python_unittest(SCRIPT ${MODULE_NAME}.py)

  # Additional build-time testing
  add_subdirectory(Testing)
endif()
