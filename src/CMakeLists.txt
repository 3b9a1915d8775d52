# Libraries, bottom-up: core -> geometry -> data, models -> train, eval -> cli. Apps stay thin.
add_subdirectory(core)
add_subdirectory(geometry)
add_subdirectory(data)
add_subdirectory(models)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(cli)
