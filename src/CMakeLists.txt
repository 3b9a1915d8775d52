# Libraries, bottom-up: core -> geometry -> data, models -> eval -> config -> train -> bench -> cli. Apps stay thin.
foreach(layer ${RAYFUSION_LAYERS})
  add_subdirectory(${layer})
endforeach()
