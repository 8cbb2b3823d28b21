#include "rtf.h"
#include "tcheck.h"
int main(void){Suite*s=suite_create("x");return tcheck_run(s);}
