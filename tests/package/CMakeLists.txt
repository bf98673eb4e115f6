# A project outside flawforge that uses its installed package, as a user's
# would (tests/package/run builds and runs it against `cmake --install`).
cmake_minimum_required(VERSION 3.24)
project(flawforge_consumer LANGUAGES CXX)
find_package(flawforge 0.1 REQUIRED COMPONENTS learn)
add_executable(consumer consumer.cc)
target_link_libraries(consumer PRIVATE flawforge::flawforge)
add_executable(consumer_learn consumer_learn.cc)
target_link_libraries(consumer_learn PRIVATE flawforge::learn)
