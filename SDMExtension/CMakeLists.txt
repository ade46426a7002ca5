cmake_minimum_required(VERSION 3.16.3...3.19.7 FATAL_ERROR)

project(SDMExtension)

#-----------------------------------------------------------------------------
# Extension meta-information
set(EXTENSION_HOMEPAGE "https://github.com/sdm-developers/SDM#readme")
set(EXTENSION_CATEGORY "Cardiac")
set(EXTENSION_CONTRIBUTORS "SDM developers")
set(EXTENSION_DESCRIPTION "Myocardial strain from tagged cine MRI with sparse deformable models (Yu et al., IPMI 2013): tag tracking, a meshless left-ventricle model robust to tracking outliers, and Green-Lagrange strain per AHA segment, shown as a strain-coloured mesh that plays with the cine.")
set(EXTENSION_ICONURL "https://raw.githubusercontent.com/sdm-developers/SDM/main/SDMExtension/SDM/Resources/Icons/SDM.png")
set(EXTENSION_SCREENSHOTURLS "https://raw.githubusercontent.com/sdm-developers/SDM/main/docs/images/slicer_mesh.png")
set(EXTENSION_DEPENDS "NA") # Specified as a list or "NA" if no dependencies

#-----------------------------------------------------------------------------
# Extension dependencies
find_package(Slicer REQUIRED)
include(${Slicer_USE_FILE})

#-----------------------------------------------------------------------------
# Extension modules
add_subdirectory(SDM)
## NEXT_MODULE

#-----------------------------------------------------------------------------
include(${Slicer_EXTENSION_GENERATE_CONFIG})
include(${Slicer_EXTENSION_CPACK})
