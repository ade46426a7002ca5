cmake_minimum_required(VERSION 3.20.6...3.22.6 FATAL_ERROR)

project(SDMExtension)

#-----------------------------------------------------------------------------
# Extension meta-information
set(EXTENSION_HOMEPAGE "https://github.com/sdm-developers/SDM#use-in-3d-slicer")
set(EXTENSION_CATEGORY "Cardiac")
set(EXTENSION_CONTRIBUTORS "SDM developers (Sparse Deformable Models project)")
set(EXTENSION_DESCRIPTION "Myocardial strain from tagged cine MRI with sparse deformable models (Yu et al., IPMI 2013): tag tracking, a meshless left-ventricle model robust to tracking outliers, and Green-Lagrange strain per AHA segment, shown as a strain-colored mesh that plays with the cine.")
set(EXTENSION_ICONURL "https://raw.githubusercontent.com/sdm-developers/SDM/main/SDMExtension/SDM/Resources/Icons/SDM.png")
set(EXTENSION_SCREENSHOTURLS "https://raw.githubusercontent.com/sdm-developers/SDM/main/docs/images/slicer_mesh.png")
set(EXTENSION_DEPENDS "NA") # Specified as a list or "NA" if no dependencies

#-----------------------------------------------------------------------------
# Extension dependencies
find_package(Slicer REQUIRED)
include(${Slicer_USE_FILE})

# sdm_logic needs Python >= 3.10: Slicer 5.8 ships Python 3.9, Slicer 5.10 ships Python 3.12.
if(Slicer_REQUIRED_PYTHON_VERSION_DOT VERSION_LESS "3.10")
  message(FATAL_ERROR "SDMExtension needs 3D Slicer 5.10 or later (Python >= 3.10); "
    "this Slicer has Python ${Slicer_REQUIRED_PYTHON_VERSION_DOT}")
endif()

#-----------------------------------------------------------------------------
# Extension modules
add_subdirectory(SDMExtension/SDM)
## NEXT_MODULE

#-----------------------------------------------------------------------------
include(${Slicer_EXTENSION_GENERATE_CONFIG})
include(${Slicer_EXTENSION_CPACK})
