# The product's documents say what the code does (issue #10 item 8): run as
#   cmake -DSOURCE_DIR=... -DFORMAT_VERSION=N -P docs_check.cmake
# Checks: archive/FORMAT.md's version table and the header's format_version row name the
# version the writer writes; no document of the product cites the developers' notes outside it
# (DESIGN.md, STYLE.md, FACTS.md, PAPERS.md live in ../shared/, which a user's clone lacks); and
# every relative link of a Markdown file in the repository resolves to a file that exists.
set(failures 0)
macro(fail msg)
  message("FAIL: ${msg}")
  math(EXPR failures "${failures} + 1")
endmacro()

file(READ "${SOURCE_DIR}/archive/FORMAT.md" spec)
if(NOT spec MATCHES "\\| format version \\| ${FORMAT_VERSION} \\|")
  fail("archive/FORMAT.md: the version table does not say format version ${FORMAT_VERSION}")
endif()
string(REGEX MATCH "\\| 8 \\| 4 \\| format_version \\|[^\n]*" row "${spec}")
string(REGEX REPLACE "^.*format_version \\|" "" row "${row}")
if(NOT row MATCHES "${FORMAT_VERSION}")
  fail("archive/FORMAT.md: the header's format_version row (${row}) does not name version ${FORMAT_VERSION}")
endif()

file(GLOB_RECURSE docs RELATIVE "${SOURCE_DIR}" "${SOURCE_DIR}/*.md")
list(FILTER docs EXCLUDE REGEX "^build")
set(checked 0)
foreach(doc IN LISTS docs)
  file(READ "${SOURCE_DIR}/${doc}" text)
  get_filename_component(dir "${SOURCE_DIR}/${doc}" DIRECTORY)
  foreach(outside DESIGN.md STYLE.md FACTS.md PAPERS.md)
    if(text MATCHES "${outside}")
      fail("${doc} cites ${outside}, a note outside the product")
    endif()
  endforeach()
  string(REGEX MATCHALL "\\]\\([^) ]+\\)" links "${text}")
  # "](target)" → "target" before the list is split: CMake does not split list items at a ';'
  # inside square brackets, and these items begin with one.
  string(REPLACE "](" "" links "${links}")
  string(REPLACE ")" "" links "${links}")
  foreach(link IN LISTS links)
    if(link MATCHES ":")  # a URL, not a file of the repository
      continue()
    endif()
    string(REGEX REPLACE "#.*$" "" target "${link}")
    if(target STREQUAL "")  # an anchor in the same file
      continue()
    endif()
    math(EXPR checked "${checked} + 1")
    if(NOT EXISTS "${dir}/${target}")
      fail("${doc}: link to ${target}, which does not exist")
    endif()
  endforeach()
endforeach()
list(LENGTH docs ndocs)
if(failures GREATER 0)
  message(FATAL_ERROR "${failures} documentation check(s) failed")
endif()
message("documentation checks passed: ${ndocs} Markdown files, ${checked} relative links")
