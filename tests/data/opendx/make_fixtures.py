#!/usr/bin/python3
"""Writes the OpenDX (.dx) fixtures of tests/unit/test_opendx.cpp and the must-reject files of
tests/data/reject/opendx/. Run with Debian's /usr/bin/python3 (it has numpy):

    /usr/bin/python3 tests/data/opendx/make_fixtures.py

The Debian `dx` program is not a reliable generator headless (shared/FACTS.md), so the files are
written here by hand following the OpenDX User's Guide, appendix B.2 "Data Explorer Native Files".
Every value is a known function of the grid index (i along x, j along y, k along z) so the test can
check each voxel exactly. DX lists counts as (x, y, z) with the LAST one (z) varying fastest in
the file; numpy's C order on an [nx, ny, nz] array is exactly that order.
"""
import os
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REJECT = os.path.join(HERE, "..", "reject", "opendx")
NX, NY, NZ = 5, 4, 3


def index_grid(nx=NX, ny=NY, nz=NZ):
    return np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")


def ascii_rows(values, per_row):
    flat = np.asarray(values).reshape(-1)
    rows = []
    for s in range(0, len(flat), per_row):
        rows.append(" ".join(repr(float(v)) if not float(v).is_integer() else str(int(v)) for v in flat[s:s + per_row]))
    return "\n".join(rows) + "\n"


def write(path, text, binary=b""):
    with open(path, "wb") as f:
        f.write(text.encode("ascii"))
        f.write(binary)


def regular_header(nx=NX, ny=NY, nz=NZ, origin=(1, -2, 0.5), delta=(0.5, 0.25, 2), num=1):
    return (f"object {num} class gridpositions counts {nx} {ny} {nz}\n"
            f"origin {origin[0]} {origin[1]} {origin[2]}\n"
            f"delta {delta[0]} 0 0\ndelta 0 {delta[1]} 0\ndelta 0 0 {delta[2]}\n"
            f"object {num + 1} class gridconnections counts {nx} {ny} {nz}\n")


def main():
    os.makedirs(REJECT, exist_ok=True)
    i, j, k = index_grid()

    # 1. Regular grid, scalar, ascii ("data follows"); value 100 i + 10 j + k.
    scalar = 100 * i + 10 * j + k
    write(os.path.join(HERE, "regular_scalar_ascii.dx"),
          "# regular 5x4x3 grid, scalar 100 i + 10 j + k, z fastest\n" + regular_header() +
          "object 3 class array type float rank 0 items 60 data follows\n" + ascii_rows(scalar, 6) +
          'attribute "dep" string "positions"\n'
          'object "pressure field" class field\n'
          'attribute "name" string "pressure"\n'
          'component "positions" value 1\ncomponent "connections" value 2\ncomponent "data" value 3\nend\n')

    # 2. Regular grid, vector (shape 3), ascii; objects referred to by quoted name; comments
    #    inside the data. Value (i + 0.5, -j, 2 k + 0.25).
    vec = np.stack([i + 0.5, -j, 2 * k + 0.25], axis=-1)
    rows = ascii_rows(vec, 3).splitlines()
    rows[0] += "  # first item: x0 y0 z0"
    write(os.path.join(HERE, "regular_vector_ascii.dx"),
          '# regular grid, vector data, references by name\n'
          'object "grid" class gridpositions counts 5 4 3\n origin 0 0 0\n delta 1 0 0\n delta 0 1 0\n delta 0 0 1\n'
          'object "cubes" class gridconnections counts 5 4 3\n'
          'object "uvw" class array type float rank 1 shape 3 items 60 data follows\n' + "\n".join(rows) + "\n"
          'attribute "dep" string "positions"\n'
          'object "velocity" class field\n'
          'component "positions" "grid"\ncomponent "connections" value "cubes"\ncomponent "data" value "uvw"\nend\n')

    # 3. Rectilinear grid as a product of irregular 1-D arrays (stretched coordinates, exact in
    #    binary), vector data as msb float32 in the data section after `end`. The y term carries a
    #    constant x component 0.5, which the product adds to every x coordinate. The z term is
    #    msb float64 in the data section too.
    xs = np.array([0.0, 0.125, 0.5, 1.125, 2.0])      # i^2 / 8
    ys = np.array([-1.0, -0.875, 0.0, 2.375])         # j^3 / 8 - 1
    zs = np.array([0.0, 1.0, 3.0])
    uvw = np.stack([i, 10 * j, 100 * k], axis=-1).astype(">f4").tobytes()
    zterm = np.stack([0 * zs, 0 * zs, zs], axis=-1).astype(">f8").tobytes()
    xrows = "\n".join(f"{x!r} 0 0" for x in xs)
    yrows = "\n".join(f"0.5 {y!r} 0" for y in ys)
    write(os.path.join(HERE, "product_vector_msb.dx"),
          "# rectilinear grid: product of three 1-D position arrays; binary msb data after end\n"
          f"object 1 class array type float rank 1 shape 3 items 5 data follows\n{xrows}\n"
          f"object 2 class array type float rank 1 shape 3 items 4 data follows\n{yrows}\n"
          f"object 3 class array type double rank 1 shape 3 items 3 msb ieee data {len(uvw)}\n"
          "object 4 class productarray\n term 1\n term 2\n term 3\n"
          "object 5 class gridconnections counts 5 4 3\n"
          "object 6 class array type float rank 1 shape 3 items 60 msb binary data 0\n"
          'attribute "dep" string "positions"\n'
          'object 7 class field\ncomponent "positions" value 4\ncomponent "connections" value 5\n'
          'component "data" value 6\nend\n', uvw + zterm)

    # 4. Binary lsb int16 data in a separate raw file, 16 bytes into it; value i - 2 j + 3 k.
    shorts = (i - 2 * j + 3 * k).astype("<i2").tobytes()
    with open(os.path.join(HERE, "separate_lsb.bin"), "wb") as f:
        f.write(b"sixteen byte pad" + shorts)
    write(os.path.join(HERE, "separate_lsb.dx"),
          "# data in a separate raw file, little-endian shorts at byte 16\n" + regular_header() +
          "object 3 class array type short rank 0 items 60 lsb binary data file separate_lsb.bin,16\n"
          'attribute "dep" string "positions"\n'
          'object 4 class field\ncomponent "positions" value 1\ncomponent "connections" value 2\n'
          'component "data" value 3\nend\n')

    # 5. Double data, binary with no byte order given (DX's default: msb); value i 0.1 + j 1e-3 +
    #    k 1e-5 evaluated in double in this order.
    dbl = (i * 0.1 + j * 1e-3 + k * 1e-5).astype(">f8").tobytes()
    write(os.path.join(HERE, "double_default_msb.dx"),
          "# double data, ieee without byte order: msb by default\n" + regular_header() +
          "object 3 class array type double rank 0 items 60 ieee data 0\n"
          'attribute "dep" string "positions"\n'
          'object 4 class field\ncomponent "positions" value 1\ncomponent "connections" value 2\n'
          'component "data" value 3\nend\n', dbl)

    # 6. A series of 3 members sharing one 4x3x2 grid; member s has value (i + s, j s, k - s) at
    #    times 0, 0.5, 1.25. Member clauses in both orders, references by name.
    si, sj, sk = index_grid(4, 3, 2)
    text = ('# a time series of 3 vector fields\n'
            'object "grid" class gridpositions counts 4 3 2\norigin 0 0 0\n'
            'delta 0.5 0 0\ndelta 0 0.5 0\ndelta 0 0 0.5\n'
            'object "mesh" class gridconnections counts 4 3 2\n')
    for s in range(3):
        v = np.stack([si + s, sj * s, sk - s], axis=-1)
        text += (f'object "u{s}" class array type float rank 1 shape 3 items 24 data follows\n' + ascii_rows(v, 6) +
                 'attribute "dep" string "positions"\n'
                 f'object "step{s}" class field\ncomponent "positions" value "grid"\n'
                 f'component "connections" value "mesh"\ncomponent "data" value "u{s}"\n')
    text += ('object "velocity" class series\n'
             'member 0 position 0.0 value "step0"\n'
             'member 1 value "step1" position 0.5\n'
             'member 2 position 1.25 value "step2"\nend\n')
    write(os.path.join(HERE, "series3.dx"), text)

    # 7. Product of regular 1-D terms (gridpositions with one count, regulararray) -> uniform
    #    grid; ubyte data after a stand-alone `data mode lsb binary` clause; value i + 5 j + 20 k.
    ub = (i + 5 * j + 20 * k).astype("u1").tobytes()
    write(os.path.join(HERE, "product_regular_ubyte.dx"),
          "# product of regular terms, ubyte data, data mode clause\n"
          "data mode lsb binary\n"
          "object 1 class gridpositions counts 5\norigin 0 0 0\ndelta 0.5 0 0\n"
          "object 2 class regulararray count 4\norigin 0 1 0\ndelta 0 0.25 0\n"
          "object 3 class gridpositions counts 3\norigin 0 0 -1\ndelta 0 0 1\n"
          "object 4 class product array\nterm 1\nterm 2\nterm 3\n"
          "object 5 class gridconnections counts 5 4 3\n"
          "object 6 class array type ubyte rank 0 items 60 data 0\n"
          'attribute "dep" string "positions"\n'
          'object 7 class field\ncomponent "positions" value 4\ncomponent "connections" value 5\n'
          'component "data" value 6\nend\n', ub)

    write_rejects()


def write_rejects():
    expected = []

    def rej(name, code, text, binary=b""):
        write(os.path.join(REJECT, name), text, binary)
        expected.append(f"{name} {code}")

    small = "object 1 class gridpositions counts 2 2 2\norigin 0 0 0\ndelta 1 0 0\ndelta 0 1 0\ndelta 0 0 1\n" \
            "object 2 class gridconnections counts 2 2 2\n"
    field = 'object 4 class field\ncomponent "positions" value 1\ncomponent "connections" value 2\n' \
            'component "data" value 3\nend\n'
    eight = "1 2 3 4 5 6 7 8\n"

    rej("truncated_ascii.dx", "truncated", small + "object 3 class array type float rank 0 items 8 data follows\n"
        "1 2 3 4 5 6 7\nattribute \"dep\" string \"positions\"\n" + field)
    rej("truncated_ascii_eof.dx", "truncated", small + "object 3 class array type float rank 0 items 8 data follows\n1 2 3\n")
    rej("trailing_ascii.dx", "trailing", small + "object 3 class array type float rank 0 items 8 data follows\n"
        "1 2 3 4 5 6 7 8 9\n" + field)
    rej("truncated_binary.dx", "truncated", small + "object 3 class array type float rank 0 items 8 msb binary data 0\n" + field,
        b"\0" * 31)
    rej("truncated_binary_follows.dx", "truncated", small +
        "object 3 class array type float rank 0 items 8 lsb binary data follows\n", b"\0" * 20)
    rej("counts_overflow.dx", "bad_dims", "object 1 class gridpositions counts 4000000 4000000 4000000\n"
        "object 2 class gridconnections counts 4000000 4000000 4000000\n"
        "object 3 class array type float rank 0 items 8 data follows\n" + eight + field)
    rej("counts_huge_integer.dx", "bad_dims", "object 1 class gridpositions counts 99999999999999999999999 2 2\n"
        "object 3 class array type float rank 0 items 8 data follows\n" + eight + field)
    rej("negative_counts.dx", "bad_dims", "object 1 class gridpositions counts 2 -2 2\n"
        "object 3 class array type float rank 0 items 8 data follows\n" + eight + field)
    rej("items_mismatch.dx", "bad_dims", small + "object 3 class array type float rank 0 items 7 data follows\n"
        "1 2 3 4 5 6 7\n" + field)
    terms = ("object 10 class array type float rank 1 shape 3 items 2 data follows\n0 0 0\n1 0 0\n"
             "object 11 class array type float rank 1 shape 3 items 2 data follows\n0 0 0\n0 1 0\n")
    prod = "object 1 class productarray\nterm 10\nterm 11\nterm 12\n"
    rej("nonmonotone_product.dx", "non_monotone", terms +
        "object 12 class array type float rank 1 shape 3 items 3 data follows\n0 0 0\n0 0 2\n0 0 1\n" + prod +
        "object 3 class array type float rank 0 items 12 data follows\n" + eight + "1 2 3 4\n" +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n')
    rej("nan_coords.dx", "not_finite", terms +
        "object 12 class array type float rank 1 shape 3 items 2 data follows\n0 0 0\n0 0 nan\n" + prod +
        "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n')
    rej("skewed_product_term.dx", "unsupported", terms +
        "object 12 class array type float rank 1 shape 3 items 2 data follows\n0 0 0\n0.1 0 1\n" + prod +
        "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n')
    rej("skewed_grid.dx", "unsupported", "object 1 class gridpositions counts 2 2 2\norigin 0 0 0\n"
        "delta 1 0.2 0\ndelta 0 1 0\ndelta 0 0 1\n"
        "object 3 class array type float rank 0 items 8 data follows\n" + eight + field)
    rej("missing_object.dx", "out_of_range", small + "object 3 class array type float rank 0 items 8 data follows\n" +
        eight + 'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 9\nend\n')
    rej("missing_named_object.dx", "out_of_range", small + "object 3 class array type float rank 0 items 8 data follows\n" +
        eight + 'object 4 class field\ncomponent "positions" value "grid"\ncomponent "data" value 3\nend\n')
    rej("dep_connections.dx", "unsupported", small + "object 3 class array type float rank 0 items 1 data follows\n"
        "5\nattribute \"dep\" string \"connections\"\n" + field)
    rej("unknown_type.dx", "bad_dtype", small + "object 3 class array type quaternion rank 0 items 8 data follows\n" +
        eight + field)
    rej("string_type.dx", "bad_dtype", small + "object 3 class array type string rank 1 shape 4 items 8 data 0\n" + field,
        b"abc\0" * 8)
    grid2 = ("object 5 class gridpositions counts 2 2 2\norigin 0 0 0\ndelta 2 0 0\ndelta 0 1 0\ndelta 0 0 1\n"
             "object 6 class array type float rank 0 items 8 data follows\n" + eight +
             'object 7 class field\ncomponent "positions" value 5\ncomponent "data" value 6\n')
    rej("series_different_grids.dx", "corrupt", small + "object 3 class array type float rank 0 items 8 data follows\n" +
        eight + 'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n' + grid2 +
        "object 8 class series\nmember 0 position 0 value 4\nmember 1 position 1 value 7\nend\n")
    rej("series_different_components.dx", "corrupt", small +
        "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        "object 5 class array type float rank 1 shape 3 items 8 data follows\n" + eight * 3 +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n'
        'object 6 class field\ncomponent "positions" value 1\ncomponent "data" value 5\n'
        "object 8 class series\nmember 0 position 0 value 4\nmember 1 position 1 value 6\nend\n")
    rej("series_times_decrease.dx", "non_monotone", small +
        "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n'
        "object 8 class series\nmember 0 position 2 value 4\nmember 1 position 1 value 4\nend\n")
    rej("series_member_gap.dx", "syntax", small + "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n'
        "object 8 class series\nmember 0 position 0 value 4\nmember 2 position 1 value 4\nend\n")
    rej("group.dx", "unsupported", small + "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n'
        'object 5 class group\nmember "a" value 4\nend\n')
    rej("multigrid.dx", "unsupported", small + "object 3 class array type float rank 0 items 8 data follows\n" + eight +
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n'
        'object 5 class multigrid\nmember 0 value 4\nend\n')
    rej("irregular_positions.dx", "unsupported", "object 1 class array type float rank 1 shape 3 items 2 data follows\n"
        "0 0 0\n1 1 1\nobject 3 class array type float rank 0 items 2 data follows\n1 2\n"
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n')
    rej("binary_without_end.dx", "syntax", small + "object 3 class array type float rank 0 items 8 msb binary data 0\n"
        'object 4 class field\ncomponent "positions" value 1\ncomponent "data" value 3\n')
    rej("unterminated_string.dx", "syntax", small + 'object "abc class field\n')
    rej("empty.dx", "syntax", "# nothing but a comment\n")
    rej("not_dx.dx", "syntax", "P6 4 4 255\n")
    rej("missing_data_file.dx", "io", small +
        "object 3 class array type float rank 0 items 8 lsb binary data file does_not_exist.bin,0\n" + field)
    rej("self_reference_cycle.dx", "syntax", 'default file "self_reference_cycle.dx"\n' + small)

    with open(os.path.join(REJECT, "EXPECTED"), "w") as f:
        f.write("\n".join(sorted(expected)) + "\n")


if __name__ == "__main__":
    main()
