# Libraries, bottom-up: core -> geometry -> data, models -> train, eval -> cli. Apps stay thin.
foreach(layer ${RAYFUSION_LAYERS})
  add_subdirectory(${layer})
endforeach()
