cmake_minimum_required(VERSION 3.8)
project(ufo_bringup)

find_package(ament_cmake REQUIRED)

# Launch files and the deployable parameter files; no code.
install(DIRECTORY config launch DESTINATION share/${PROJECT_NAME})

ament_package()
