"""Machine records for benchmarks: the processor model and vector extension read from
/proc/cpuinfo as Linux writes it."""

from core.provenance import cpu_model, machine_info

# the layout of Linux's /proc/cpuinfo (tabs before the colon), two processors
CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 17
model name\t: AMD EPYC 9R14 96-Core Processor
flags\t\t: fpu vme de pse tsc msr sse sse2 ssse3 fma cx16 sse4_1 sse4_2 avx avx2 avx512f avx512dq
bugs\t\t: sysret_ss_attrs

processor\t: 1
model name\t: AMD EPYC 9R14 96-Core Processor
flags\t\t: fpu vme de pse tsc msr sse sse2 ssse3 fma cx16 sse4_1 sse4_2 avx avx2 avx512f avx512dq
"""


def test_cpu_model_reads_the_model_and_the_widest_vector_extension():
    assert cpu_model(CPUINFO) == ("AMD EPYC 9R14 96-Core Processor", "avx512")
    avx2 = CPUINFO.replace(" avx512f avx512dq", "")
    assert cpu_model(avx2)[1] == "avx2"
    assert cpu_model(avx2.replace(" avx2", "").replace(" sse4_2", ""))[1] == ""
    # an avx512 sub-extension without the foundation is not AVX-512
    assert cpu_model(CPUINFO.replace(" avx512f", ""))[1] == "avx2"


def test_machine_info_records_cpu_and_load():
    info = machine_info()
    assert set(info) >= {"python", "platform", "cpus", "cpu_model", "simd", "load_1min"}
    assert info["simd"] in ("avx512", "avx2", "sse4_2", "")
    assert info["load_1min"] == "" or float(info["load_1min"]) >= 0
