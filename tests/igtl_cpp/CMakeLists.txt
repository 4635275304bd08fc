# The reference C++ OpenIGTLink programs the interoperability tests run (tests/test_igtl_cpp.py):
# three of Debian's openigtlink-examples, built from their sources as shipped, and
# igtl_dump, which prints what the library itself decodes from echovox, bit for bit.
cmake_minimum_required(VERSION 3.13)
project(echovox_igtl_interop CXX)
find_package(OpenIGTLink REQUIRED)
include(${OpenIGTLink_USE_FILE})
set(EXAMPLES "/usr/share/doc/openigtlink-examples/examples" CACHE PATH "openigtlink-examples sources")
add_executable(TrackerServer ${EXAMPLES}/Tracker/TrackerServer.cxx)
add_executable(ImagerServer ${EXAMPLES}/Imager/ImagerServer.cxx)
add_executable(ReceiveClient ${EXAMPLES}/Receiver/ReceiveClient.cxx)
add_executable(igtl_dump igtl_dump.cxx)
foreach(t TrackerServer ImagerServer ReceiveClient igtl_dump)
  target_link_libraries(${t} OpenIGTLink)
endforeach()
